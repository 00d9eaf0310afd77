#include "server/gateway/stream_header.h"

#include <fmt/format.h>

#include <cstring>

namespace holocap::server {
namespace {

template <class T>
void PutLe(T value, std::string* out) {
  for (size_t i = 0; i < sizeof(T); ++i) out->push_back(static_cast<char>((value >> (8 * i)) & 0xff));
}

template <class T>
T GetLe(std::string_view bytes, size_t offset) {
  T value = 0;
  for (size_t i = 0; i < sizeof(T); ++i)
    value |= static_cast<T>(static_cast<uint8_t>(bytes[offset + i])) << (8 * i);
  return value;
}

}  // namespace

std::string EncodeStreamHeader(const StreamHeader& header) {
  std::string out(kStreamMagic, 4);
  out.reserve(kStreamHeaderBytes);
  PutLe<uint32_t>(kStreamHeaderBytes, &out);
  PutLe<uint64_t>(header.frame_id, &out);
  PutLe<uint64_t>(header.capture_time_ns, &out);
  PutLe<uint32_t>(header.geometry_bytes, &out);
  PutLe<uint32_t>(header.texture_bytes, &out);
  PutLe<uint32_t>(header.flags, &out);
  PutLe<uint32_t>(header.reserved, &out);
  return out;
}

Result<StreamHeader> DecodeStreamHeader(std::string_view message) {
  if (message.size() < kStreamHeaderBytes)
    return InvalidArgumentError(fmt::format("stream message: {} bytes, shorter than the {}-byte HCM1 header",
                                            message.size(), kStreamHeaderBytes));
  if (std::memcmp(message.data(), kStreamMagic, 4) != 0)
    return InvalidArgumentError("stream message: magic is not \"HCM1\" (not a holocap mesh message, or a newer "
                                "protocol: check the welcome's protocol)");
  StreamHeader h;
  h.header_bytes = GetLe<uint32_t>(message, 4);
  h.frame_id = GetLe<uint64_t>(message, 8);
  h.capture_time_ns = GetLe<uint64_t>(message, 16);
  h.geometry_bytes = GetLe<uint32_t>(message, 24);
  h.texture_bytes = GetLe<uint32_t>(message, 28);
  h.flags = GetLe<uint32_t>(message, 32);
  h.reserved = GetLe<uint32_t>(message, 36);
  if (h.header_bytes < kStreamHeaderBytes)
    return InvalidArgumentError(fmt::format("stream message: header_bytes {} < {}", h.header_bytes, kStreamHeaderBytes));
  const uint64_t total = uint64_t{h.header_bytes} + h.geometry_bytes + h.texture_bytes;
  if (total != message.size())
    return InvalidArgumentError(fmt::format(
        "stream message: header_bytes {} + geometry_bytes {} + texture_bytes {} = {}, but the message has {} bytes",
        h.header_bytes, h.geometry_bytes, h.texture_bytes, total, message.size()));
  return h;
}

}  // namespace holocap::server
