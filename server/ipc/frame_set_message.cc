#include "server/ipc/frame_set_message.h"

#include <fmt/format.h>

#include <algorithm>
#include <cstring>

#include "server/ipc/byte_codec.h"

namespace holocap::server::ipc {
namespace {

constexpr char kMagic[4] = {'H', 'C', 'F', 'S'};
constexpr uint32_t kVersion = 1;
constexpr uint32_t kFlagPresent = 1, kFlagMissing = 2, kFlagExcluded = 4;

// memcpy with a null pointer is undefined even for 0 bytes (an empty image's data()).
void Copy(void* dst, const void* src, size_t n) {
  if (n != 0) std::memcpy(dst, src, n);
}

uint64_t PixelBytes(const capture::Frame& f) {
  return static_cast<uint64_t>(f.depth.counts.size()) * 2 + static_cast<uint64_t>(f.color.size()) * 3 +
         static_cast<uint64_t>(f.mask.size());
}

}  // namespace

uint64_t FrameSetMessageBytes(const FrameSetMessage& m) {
  uint64_t bytes = kFrameSetMessageHeaderBytes +
                   kFrameSetMessageViewBytes * (m.set.frames.size() + m.missing.size() + m.excluded.size());
  for (const capture::Frame& f : m.set.frames) bytes += PixelBytes(f);
  return bytes;
}

uint64_t MaxFrameSetMessageBytes(const calib::Rig& rig) {
  uint64_t bytes = kFrameSetMessageHeaderBytes;
  for (const calib::Sensor& s : rig.sensors) {
    const uint64_t depth = static_cast<uint64_t>(s.depth.width) * s.depth.height;
    const uint64_t color = static_cast<uint64_t>(s.color.width) * s.color.height;
    bytes += kFrameSetMessageViewBytes + depth * 2 + color * 3 + depth;  // depth, colour, mask
  }
  return bytes;
}

// Header (64 bytes): 0 magic "HCFS", 4 version u32, 8 frame_id u64, 16 capture_time_ns u64,
// 24 rig_time_ns i64, 32 set_index i64, 40 views u32, 44..64 reserved.
// View record (64 bytes): 0 sensor_index u32, 4 flags u32 (1 present, 2 missing, 4 excluded),
// 8 stamp_ns i64, 16 depth_width u32, 20 depth_height u32, 24 unit_m f64, 32 color_width u32,
// 36 color_height u32, 40 mask_width u32, 44 mask_height u32, 48..64 reserved.
// Then per present view in record order: depth (u16 × w × h), colour (RGB8 × w × h), mask (u8 × w × h).
void EncodeFrameSetMessage(const FrameSetMessage& m, std::string* out) {
  const uint32_t views = static_cast<uint32_t>(m.set.frames.size() + m.missing.size() + m.excluded.size());
  out->assign(FrameSetMessageBytes(m), '\0');
  char* p = out->data();
  std::memcpy(p, kMagic, 4);
  StoreLe<uint32_t>(kVersion, p + 4);
  StoreLe<uint64_t>(m.frame_id, p + 8);
  StoreLe<uint64_t>(m.capture_time_ns, p + 16);
  StoreLe<int64_t>(m.set.rig_time_ns, p + 24);
  StoreLe<int64_t>(m.set.index, p + 32);
  StoreLe<uint32_t>(views, p + 40);
  char* record = p + kFrameSetMessageHeaderBytes;
  char* pixels = record + static_cast<size_t>(views) * kFrameSetMessageViewBytes;
  for (const capture::Frame& f : m.set.frames) {
    StoreLe<uint32_t>(static_cast<uint32_t>(f.sensor_index), record);
    StoreLe<uint32_t>(kFlagPresent, record + 4);
    StoreLe<int64_t>(f.stamp_ns, record + 8);
    StoreLe<uint32_t>(static_cast<uint32_t>(f.depth.width()), record + 16);
    StoreLe<uint32_t>(static_cast<uint32_t>(f.depth.height()), record + 20);
    StoreLe<double>(f.depth.unit_m, record + 24);
    StoreLe<uint32_t>(static_cast<uint32_t>(f.color.width()), record + 32);
    StoreLe<uint32_t>(static_cast<uint32_t>(f.color.height()), record + 36);
    StoreLe<uint32_t>(static_cast<uint32_t>(f.mask.width()), record + 40);
    StoreLe<uint32_t>(static_cast<uint32_t>(f.mask.height()), record + 44);
    record += kFrameSetMessageViewBytes;
    Copy(pixels, f.depth.counts.data(), f.depth.counts.size() * 2);
    pixels += f.depth.counts.size() * 2;
    Copy(pixels, f.color.data(), f.color.size() * 3);
    pixels += f.color.size() * 3;
    Copy(pixels, f.mask.data(), f.mask.size());
    pixels += f.mask.size();
  }
  for (const auto& [list, flag] : {std::pair{&m.missing, kFlagMissing}, std::pair{&m.excluded, kFlagExcluded}}) {
    for (const int bar : *list) {
      StoreLe<uint32_t>(static_cast<uint32_t>(bar), record);
      StoreLe<uint32_t>(flag, record + 4);
      record += kFrameSetMessageViewBytes;
    }
  }
}

std::string EncodeFrameSetMessage(const FrameSetMessage& m) {
  std::string out;
  EncodeFrameSetMessage(m, &out);
  return out;
}

Result<FrameSetMessage> DecodeFrameSetMessage(std::string_view in) {
  if (in.size() < kFrameSetMessageHeaderBytes)
    return DataLossError(fmt::format("frame set message: {} bytes, shorter than the {} byte header", in.size(),
                                     kFrameSetMessageHeaderBytes));
  const char* p = in.data();
  if (std::memcmp(p, kMagic, 4) != 0) return DataLossError("frame set message: magic is not 'HCFS'");
  if (const uint32_t v = LoadLe<uint32_t>(p + 4); v != kVersion)
    return DataLossError(fmt::format("frame set message: version {} (this build reads {})", v, kVersion));
  FrameSetMessage m;
  m.frame_id = LoadLe<uint64_t>(p + 8);
  m.capture_time_ns = LoadLe<uint64_t>(p + 16);
  m.set.rig_time_ns = LoadLe<int64_t>(p + 24);
  m.set.index = LoadLe<int64_t>(p + 32);
  const uint64_t views = LoadLe<uint32_t>(p + 40);
  const uint64_t records_end = kFrameSetMessageHeaderBytes + views * kFrameSetMessageViewBytes;
  if (records_end > in.size())
    return DataLossError(fmt::format("frame set message: {} view records need {} bytes, the message has {}", views,
                                     records_end, in.size()));
  uint64_t offset = records_end;
  for (uint64_t i = 0; i < views; ++i) {
    const char* r = p + kFrameSetMessageHeaderBytes + i * kFrameSetMessageViewBytes;
    const int sensor = static_cast<int>(LoadLe<uint32_t>(r));
    const uint32_t flags = LoadLe<uint32_t>(r + 4);
    if (flags == kFlagMissing) {
      m.missing.push_back(sensor);
      continue;
    }
    if (flags == kFlagExcluded) {
      m.excluded.push_back(sensor);
      continue;
    }
    if (flags != kFlagPresent)
      return DataLossError(fmt::format("frame set message: view {} has flags {} (expected 1, 2 or 4)", i, flags));
    const uint64_t dw = LoadLe<uint32_t>(r + 16), dh = LoadLe<uint32_t>(r + 20);
    const uint64_t cw = LoadLe<uint32_t>(r + 32), ch = LoadLe<uint32_t>(r + 36);
    const uint64_t mw = LoadLe<uint32_t>(r + 40), mh = LoadLe<uint32_t>(r + 44);
    // Each side below 2^16 keeps the products far from overflow.
    if (dw > 65535 || dh > 65535 || cw > 65535 || ch > 65535 || mw > 65535 || mh > 65535)
      return DataLossError(fmt::format("frame set message: view {} has an image side above 65535", i));
    const uint64_t need = dw * dh * 2 + cw * ch * 3 + mw * mh;
    if (offset + need > in.size())
      return DataLossError(fmt::format("frame set message: view {} needs {} pixel bytes at offset {}, the message has {}",
                                       i, need, offset, in.size()));
    capture::Frame f;
    f.sensor_index = sensor;
    f.stamp_ns = LoadLe<int64_t>(r + 8);
    f.depth.unit_m = LoadLe<double>(r + 24);
    f.depth.counts = Image<uint16_t>(static_cast<int>(dw), static_cast<int>(dh));
    Copy(f.depth.counts.data(), p + offset, dw * dh * 2);
    offset += dw * dh * 2;
    f.color = ColorImage(static_cast<int>(cw), static_cast<int>(ch));
    Copy(f.color.data(), p + offset, cw * ch * 3);
    offset += cw * ch * 3;
    f.mask = Mask(static_cast<int>(mw), static_cast<int>(mh));
    Copy(f.mask.data(), p + offset, mw * mh);
    offset += mw * mh;
    m.set.frames.push_back(std::move(f));
  }
  if (offset != in.size())
    return DataLossError(fmt::format("frame set message: views end at byte {}, the message has {}", offset, in.size()));
  return m;
}

}  // namespace holocap::server::ipc
