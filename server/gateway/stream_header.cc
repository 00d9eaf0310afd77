#include "server/gateway/stream_header.h"

#include <fmt/format.h>

#include <cstring>

#include "server/ipc/byte_codec.h"

namespace holocap::server {

std::string EncodeStreamHeader(const StreamHeader& header) {
  ipc::ByteWriter out;
  out.PutBytes(std::string_view(kStreamMagic, 4));
  out.Put<uint32_t>(kStreamHeaderBytes);
  out.Put<uint64_t>(header.frame_id);
  out.Put<uint64_t>(header.capture_time_ns);
  out.Put<uint32_t>(header.geometry_bytes);
  out.Put<uint32_t>(header.texture_bytes);
  out.Put<uint32_t>(header.flags);
  out.Put<uint32_t>(header.reserved);
  return out.Take();
}

Result<StreamHeader> DecodeStreamHeader(std::string_view message) {
  if (message.size() < kStreamHeaderBytes)
    return InvalidArgumentError(fmt::format("stream message: {} bytes, shorter than the {}-byte HCM1 header",
                                            message.size(), kStreamHeaderBytes));
  if (std::memcmp(message.data(), kStreamMagic, 4) != 0)
    return InvalidArgumentError("stream message: magic is not \"HCM1\" (not a holocap mesh message, or a newer "
                                "protocol: check the welcome's protocol)");
  StreamHeader h;
  h.header_bytes = ipc::LoadLe<uint32_t>(message.data() + 4);
  h.frame_id = ipc::LoadLe<uint64_t>(message.data() + 8);
  h.capture_time_ns = ipc::LoadLe<uint64_t>(message.data() + 16);
  h.geometry_bytes = ipc::LoadLe<uint32_t>(message.data() + 24);
  h.texture_bytes = ipc::LoadLe<uint32_t>(message.data() + 28);
  h.flags = ipc::LoadLe<uint32_t>(message.data() + 32);
  h.reserved = ipc::LoadLe<uint32_t>(message.data() + 36);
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
