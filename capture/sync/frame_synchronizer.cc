#include "capture/sync/frame_synchronizer.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

namespace holocap::capture {

const char* BarStateName(BarState s) {
  switch (s) {
    case BarState::kWaiting: return "waiting";
    case BarState::kOk: return "ok";
    case BarState::kOutOfSync: return "out-of-sync";
    case BarState::kSilent: return "silent";
  }
  return "?";
}

const char* SyncEventName(SyncEvent::Kind k) {
  switch (k) {
    case SyncEvent::Kind::kLostSync: return "lost-sync";
    case SyncEvent::Kind::kResynced: return "resynced";
    case SyncEvent::Kind::kSilent: return "silent";
    case SyncEvent::Kind::kReturned: return "returned";
  }
  return "?";
}

Status FrameSynchronizerOptions::Validate() const {
  if (!(fps > 0 && fps < 10000)) return InvalidArgumentError(fmt::format("sync fps must be in (0, 10000), got {}", fps));
  if (!(lost_sync_periods > 0 && lost_sync_periods < 0.5))
    return InvalidArgumentError(fmt::format("sync lost_sync_periods must be in (0, 0.5), got {}", lost_sync_periods));
  if (lost_sync_frames < 1 || recover_frames < 1)
    return InvalidArgumentError("sync lost_sync_frames and recover_frames must be >= 1");
  if (!(watchdog_periods >= 1)) return InvalidArgumentError(fmt::format("sync watchdog_periods must be >= 1, got {}", watchdog_periods));
  if (!(set_wait_periods > 0)) return InvalidArgumentError(fmt::format("sync set_wait_periods must be > 0, got {}", set_wait_periods));
  if (tolerance_ns != -1 && (tolerance_ns < 0 || tolerance_ns * 2 > period_ns()))
    return InvalidArgumentError(fmt::format("sync tolerance_ns must be -1 or in [0, period/2 = {}], got {}",
                                            period_ns() / 2, tolerance_ns));
  return OkStatus();
}

Result<std::unique_ptr<FrameSynchronizer>> FrameSynchronizer::Create(std::vector<int64_t> time_offsets_ns,
                                                                     const FrameSynchronizerOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (time_offsets_ns.empty()) return InvalidArgumentError("FrameSynchronizer: no bars");
  return std::unique_ptr<FrameSynchronizer>(new FrameSynchronizer(std::move(time_offsets_ns), options));
}

FrameSynchronizer::FrameSynchronizer(std::vector<int64_t> offsets, const FrameSynchronizerOptions& options)
    : offsets_(std::move(offsets)), options_(options), bars_(offsets_.size()) {
  period_ = options_.period_ns();
  tolerance_ = options_.tolerance_ns >= 0 ? options_.tolerance_ns : period_ / 4;
  lost_threshold_ = static_cast<int64_t>(options_.lost_sync_periods * static_cast<double>(period_));
}

void FrameSynchronizer::Push(Frame frame, int64_t arrival_ns) {
  std::lock_guard lock(mu_);
  const int bar = frame.sensor_index;
  if (bar < 0 || bar >= bars()) return;
  if (!started_) started_ = true, start_ns_ = arrival_ns;
  BarSyncStatus& b = bars_[bar];
  ++b.frames;
  b.last_arrival_ns = arrival_ns;
  const int64_t rig = frame.stamp_ns + offsets_[bar];
  if (b.state == BarState::kSilent) {
    b.state = BarState::kOk;
    b.consecutive_bad = b.consecutive_good = 0;
    events_.push_back({SyncEvent::Kind::kReturned, bar, arrival_ns, rig, 0});
  } else if (b.state == BarState::kWaiting) {
    b.state = BarState::kOk;
  }
  if (!have_grid_) have_grid_ = true, grid_ns_ = rig, grid_slot_ = 0;
  const double rel = static_cast<double>(rig - grid_ns_) / static_cast<double>(period_);
  const int64_t slot = grid_slot_ + static_cast<int64_t>(std::llround(rel));
  if (slot <= last_emitted_slot_) {
    ++b.late;
    return;
  }
  OpenSet& set = open_[slot];
  if (set.frames.empty()) set.first_arrival_ns = arrival_ns;
  for (const Frame& f : set.frames)
    if (f.sensor_index == bar) {
      ++b.off_slot;  // two frames of one bar in one slot: keep the first
      return;
    }
  set.frames.push_back(std::move(frame));
  if (Complete(set)) EmitThrough(slot, arrival_ns, &ready_);
}

bool FrameSynchronizer::Complete(const OpenSet& s) const {
  for (int bar = 0; bar < bars(); ++bar) {
    const BarState st = bars_[bar].state;
    if (st != BarState::kOk && st != BarState::kWaiting) continue;
    bool have = false;
    for (const Frame& f : s.frames) have |= f.sensor_index == bar;
    if (!have) return false;
  }
  return true;
}

void FrameSynchronizer::EmitThrough(int64_t slot, int64_t now_ns, std::vector<SyncedSet>* out) {
  while (!open_.empty() && open_.begin()->first <= slot) {
    auto node = open_.extract(open_.begin());
    out->push_back(Emit(node.key(), std::move(node.mapped()), now_ns));
  }
}

SyncedSet FrameSynchronizer::Emit(int64_t slot, OpenSet s, int64_t now_ns) {
  // Reference: median rig time of the admitted bars' frames (all frames when none is admitted).
  std::vector<int64_t> times;
  for (const Frame& f : s.frames)
    if (bars_[f.sensor_index].state == BarState::kOk) times.push_back(f.stamp_ns + offsets_[f.sensor_index]);
  if (times.empty())
    for (const Frame& f : s.frames) times.push_back(f.stamp_ns + offsets_[f.sensor_index]);
  std::sort(times.begin(), times.end());
  const size_t n = times.size();
  const int64_t ref = n % 2 ? times[n / 2] : times[n / 2 - 1] + (times[n / 2] - times[n / 2 - 1]) / 2;

  SyncedSet out;
  out.set.index = next_index_++;
  out.set.rig_time_ns = ref;
  std::vector<bool> present(bars(), false);
  for (Frame& f : s.frames) {
    const int bar = f.sensor_index;
    BarSyncStatus& b = bars_[bar];
    const int64_t rig = f.stamp_ns + offsets_[bar];
    const int64_t offset = rig - ref;
    b.last_offset_ns = offset;
    const bool bad = std::llabs(offset) > lost_threshold_;
    if (bad) {
      ++b.consecutive_bad;
      b.consecutive_good = 0;
    } else {
      ++b.consecutive_good;
      b.consecutive_bad = 0;
    }
    if (b.state == BarState::kOk && b.consecutive_bad >= options_.lost_sync_frames) {
      b.state = BarState::kOutOfSync;
      ++b.sync_losses;
      events_.push_back({SyncEvent::Kind::kLostSync, bar, now_ns, rig, offset});
    } else if (b.state == BarState::kOutOfSync && b.consecutive_good >= options_.recover_frames) {
      b.state = BarState::kOk;
      events_.push_back({SyncEvent::Kind::kResynced, bar, now_ns, rig, offset});
    }
    if (std::llabs(offset) > tolerance_) {
      ++b.off_slot;  // admitted or not, this frame is off its slot
      continue;
    }
    if (b.state != BarState::kOk) {
      ++b.recovering;  // in its slot, but the bar is still proving it is back in sync
      continue;
    }
    present[bar] = true;
    ++b.in_sets;
    out.set.frames.push_back(std::move(f));
  }
  for (int bar = 0; bar < bars(); ++bar) {
    const BarState st = bars_[bar].state;
    if (st == BarState::kOutOfSync || st == BarState::kSilent) {
      out.excluded.push_back(bar);
    } else if (!present[bar]) {
      out.missing.push_back(bar);
      ++bars_[bar].missing;
    }
  }
  std::sort(out.set.frames.begin(), out.set.frames.end(),
            [](const Frame& a, const Frame& b) { return a.sensor_index < b.sensor_index; });
  grid_ns_ = ref;
  grid_slot_ = slot;
  last_emitted_slot_ = slot;
  return out;
}

void FrameSynchronizer::Watchdog(int64_t now_ns) {
  if (!started_) return;
  const int64_t limit = static_cast<int64_t>(options_.watchdog_periods * static_cast<double>(period_));
  for (int bar = 0; bar < bars(); ++bar) {
    BarSyncStatus& b = bars_[bar];
    if (b.state == BarState::kSilent) continue;
    const int64_t last = b.state == BarState::kWaiting ? start_ns_ : b.last_arrival_ns;
    if (now_ns - last > limit) {
      b.state = BarState::kSilent;
      ++b.silences;
      events_.push_back({SyncEvent::Kind::kSilent, bar, now_ns, 0, 0});
    }
  }
}

std::vector<SyncedSet> FrameSynchronizer::Poll(int64_t now_ns) {
  std::lock_guard lock(mu_);
  std::vector<SyncedSet> out = std::move(ready_);
  ready_.clear();
  const int64_t wait = static_cast<int64_t>(options_.set_wait_periods * static_cast<double>(period_));
  // The latest slot that is complete (a bar went silent) or waited long enough.
  auto emit_due = [&] {
    int64_t through = INT64_MIN;
    for (const auto& [slot, set] : open_)
      if (Complete(set) || now_ns - set.first_arrival_ns >= wait) through = slot;
    if (through != INT64_MIN) EmitThrough(through, now_ns, &out);
  };
  // Sets already due leave before the watchdog judges the bars: after a late Poll (a descheduled
  // consumer) a bar that has gone quiet since must not lose the frames it did deliver to them.
  emit_due();
  Watchdog(now_ns);
  emit_due();
  return out;
}

std::vector<SyncedSet> FrameSynchronizer::Flush() {
  std::lock_guard lock(mu_);
  std::vector<SyncedSet> out = std::move(ready_);
  ready_.clear();
  if (!open_.empty()) EmitThrough(open_.rbegin()->first, bars_.empty() ? 0 : bars_[0].last_arrival_ns, &out);
  return out;
}

std::vector<SyncEvent> FrameSynchronizer::TakeEvents() {
  std::lock_guard lock(mu_);
  std::vector<SyncEvent> out = std::move(events_);
  events_.clear();
  return out;
}

BarSyncStatus FrameSynchronizer::status(int bar) const {
  std::lock_guard lock(mu_);
  return bars_.at(bar);
}

int64_t FrameSynchronizer::sets_emitted() const {
  std::lock_guard lock(mu_);
  return next_index_;
}

}  // namespace holocap::capture
