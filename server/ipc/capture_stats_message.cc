#include "server/ipc/capture_stats_message.h"

#include <fmt/format.h>

#include "server/ipc/byte_codec.h"

namespace holocap::server::ipc {
namespace {

constexpr char kMagic[4] = {'H', 'C', 'C', 'S'};
constexpr uint32_t kVersion = 1;
constexpr uint32_t kMaxBars = 1024, kMaxCounters = 1024, kMaxString = 4096;

}  // namespace

// 0 magic "HCCS", 4 version u32, 8 sets u64, 16 published u64, 24 generation u64,
// 32 monotonic_ns u64, 40 bars u32; then per bar: id (u32 length + bytes), fps f64, frames i64,
// missing i64, excluded i64, offset_ns i64, state u32 (0 waiting, 1 ok, 2 out of sync, 3 silent),
// health: frames i64, incomplete i64, disconnects i64, reconnects i64, connected u32, counters u32,
// then per counter: name (u32 length + bytes), value i64.
std::string EncodeCaptureStatsMessage(const CaptureStatsMessage& m) {
  ByteWriter w;
  for (char c : kMagic) w.Put<char>(c);
  w.Put<uint32_t>(kVersion);
  w.Put<uint64_t>(m.sets);
  w.Put<uint64_t>(m.published);
  w.Put<uint64_t>(m.generation);
  w.Put<uint64_t>(m.monotonic_ns);
  w.Put<uint32_t>(static_cast<uint32_t>(m.bars.size()));
  for (const capture::BarLiveStats& b : m.bars) {
    w.PutString(b.id);
    w.Put<double>(b.fps);
    w.Put<int64_t>(b.frames);
    w.Put<int64_t>(b.missing);
    w.Put<int64_t>(b.excluded);
    w.Put<int64_t>(b.offset_ns);
    w.Put<uint32_t>(static_cast<uint32_t>(b.state));
    w.Put<int64_t>(b.health.frames);
    w.Put<int64_t>(b.health.incomplete);
    w.Put<int64_t>(b.health.disconnects);
    w.Put<int64_t>(b.health.reconnects);
    w.Put<uint32_t>(b.health.connected ? 1 : 0);
    w.Put<uint32_t>(static_cast<uint32_t>(b.health.counters.size()));
    for (const auto& [name, value] : b.health.counters) {
      w.PutString(name);
      w.Put<int64_t>(value);
    }
  }
  return w.Take();
}

Result<CaptureStatsMessage> DecodeCaptureStatsMessage(std::string_view in) {
  ByteReader r(in);
  char magic[4];
  for (char& c : magic)
    if (!r.Get(&c)) return DataLossError(fmt::format("capture stats message: {} bytes, shorter than the header", in.size()));
  if (std::memcmp(magic, kMagic, 4) != 0) return DataLossError("capture stats message: magic is not 'HCCS'");
  uint32_t version = 0, bars = 0;
  CaptureStatsMessage m;
  if (!r.Get(&version) || !r.Get(&m.sets) || !r.Get(&m.published) || !r.Get(&m.generation) ||
      !r.Get(&m.monotonic_ns) || !r.Get(&bars))
    return DataLossError(fmt::format("capture stats message: {} bytes, shorter than the header", in.size()));
  if (version != kVersion)
    return DataLossError(fmt::format("capture stats message: version {} (this build reads {})", version, kVersion));
  if (bars > kMaxBars) return DataLossError(fmt::format("capture stats message: {} bars (at most {})", bars, kMaxBars));
  for (uint32_t i = 0; i < bars; ++i) {
    capture::BarLiveStats b;
    uint32_t state = 0, connected = 0, counters = 0;
    if (!r.GetString(kMaxString, &b.id) || !r.Get(&b.fps) || !r.Get(&b.frames) || !r.Get(&b.missing) || !r.Get(&b.excluded) ||
        !r.Get(&b.offset_ns) || !r.Get(&state) || !r.Get(&b.health.frames) || !r.Get(&b.health.incomplete) ||
        !r.Get(&b.health.disconnects) || !r.Get(&b.health.reconnects) || !r.Get(&connected) || !r.Get(&counters))
      return DataLossError(fmt::format("capture stats message: bar {} is cut short at byte {}", i, r.pos()));
    if (state > static_cast<uint32_t>(capture::BarState::kSilent))
      return DataLossError(fmt::format("capture stats message: bar {} has state {} (0…3)", i, state));
    if (counters > kMaxCounters)
      return DataLossError(fmt::format("capture stats message: bar {} has {} counters (at most {})", i, counters,
                                       kMaxCounters));
    b.state = static_cast<capture::BarState>(state);
    b.health.connected = connected != 0;
    for (uint32_t k = 0; k < counters; ++k) {
      std::string name;
      int64_t value = 0;
      if (!r.GetString(kMaxString, &name) || !r.Get(&value))
        return DataLossError(fmt::format("capture stats message: bar {} counter {} is cut short", i, k));
      b.health.counters[name] = value;
    }
    m.bars.push_back(std::move(b));
  }
  if (!r.AtEnd())
    return DataLossError(fmt::format("capture stats message: {} trailing bytes after bar {}", in.size() - r.pos(), bars));
  return m;
}

CaptureStatsMessage AddCaptureTotals(const CaptureStatsMessage& base, CaptureStatsMessage current) {
  current.sets += base.sets;
  current.published += base.published;
  for (capture::BarLiveStats& b : current.bars) {
    for (const capture::BarLiveStats& old : base.bars) {
      if (old.id != b.id) continue;
      b.frames += old.frames;
      b.missing += old.missing;
      b.excluded += old.excluded;
      b.health.frames += old.health.frames;
      b.health.incomplete += old.health.incomplete;
      b.health.disconnects += old.health.disconnects;
      b.health.reconnects += old.health.reconnects;
      for (const auto& [name, value] : old.health.counters) b.health.counters[name] += value;
      break;
    }
  }
  return current;
}

}  // namespace holocap::server::ipc
