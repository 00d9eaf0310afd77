// Groups the frames of N sensor bars into frame sets by timestamp, and watches each bar's clock
// and arrivals (reliability.md §2: detect trouble from arrivals, not library timeouts).
//
// Timeline. Frame times are rig times (stamp + the sensor's time_offset_ns). A frame goes to the
// slot of a reference grid (nominal period 1/fps) nearest its rig time. When a slot's set leaves,
// its reference time is the median rig time of the admitted bars' frames in it (of all its frames
// when none is admitted), each frame's sync offset is its distance from that median, and the grid
// is re-anchored there. So one bad bar cannot drag the reference (with 3 or more bars; with 2 the
// median is the mean and both bars see half the offset).
//
// Per bar, judged when a set leaves:
//   * a frame whose |offset| > tolerance_ns is not put in the set (counted as off_slot);
//   * |offset| > lost_sync_periods·period for lost_sync_frames frames in a row → kOutOfSync,
//     excluded from sets (a kLostSync event); after recover_frames frames in a row within that
//     threshold it is re-admitted (kResynced); the in-slot frames before that count as recovering;
//   * no frame for watchdog_periods·period of arrival time → kSilent (kSilent event, from Poll,
//     after the sets already due have left with the frames it did deliver); its next frame brings
//     it back (kReturned).
// A set leaves when every admitted or not-yet-seen bar has a frame in it, or set_wait_periods·
// period after its first frame arrived; absent admitted bars are listed in `missing`, bars out of
// sync or silent in `excluded`. Sets leave in time order, numbered 0, 1, 2, ...; a frame for an
// already emitted slot is late (counted, dropped).
//
// Thread-safe: Push() from the source threads, Poll() from the consumer.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <vector>

#include "capture/frame.h"
#include "core/status.h"

namespace holocap::capture {

struct FrameSynchronizerOptions {
  double fps = 30.0;
  int64_t tolerance_ns = -1;        // set membership; -1: a quarter period
  double lost_sync_periods = 0.25;  // offset threshold of the sync-loss detector
  int lost_sync_frames = 3;
  int recover_frames = 3;
  double watchdog_periods = 3.0;
  double set_wait_periods = 1.0;

  Status Validate() const;  // kInvalidArgument naming the field
  int64_t period_ns() const { return static_cast<int64_t>(1e9 / fps + 0.5); }
};

enum class BarState { kWaiting, kOk, kOutOfSync, kSilent };
const char* BarStateName(BarState s);

struct BarSyncStatus {
  BarState state = BarState::kWaiting;
  int64_t last_offset_ns = 0;   // of its latest frame
  int64_t last_arrival_ns = 0;
  int64_t frames = 0;           // pushed
  int64_t in_sets = 0;          // put into emitted sets
  int64_t missing = 0;          // emitted sets without this bar's frame
  int64_t off_slot = 0;         // frames outside tolerance_ns (admitted or not)
  int64_t recovering = 0;       // frames in their slot, left out while kOutOfSync (< recover_frames)
  int64_t late = 0;             // frames for slots already emitted
  int64_t sync_losses = 0;      // kLostSync events
  int64_t silences = 0;         // kSilent events
  int consecutive_bad = 0;
  int consecutive_good = 0;
};

struct SyncEvent {
  enum class Kind { kLostSync, kResynced, kSilent, kReturned };
  Kind kind;
  int bar = 0;
  int64_t at_ns = 0;      // arrival clock (Push/Poll time) when it was decided
  int64_t rig_ns = 0;     // rig time of the deciding frame (kLostSync, kResynced, kReturned)
  int64_t offset_ns = 0;  // its offset
};
const char* SyncEventName(SyncEvent::Kind k);

struct SyncedSet {
  FrameSet set;
  std::vector<int> missing;   // admitted bars without a frame in the set
  std::vector<int> excluded;  // bars out of sync or silent when the set left
};

class FrameSynchronizer {
 public:
  // `time_offsets_ns`: per bar, added to a frame's stamp to get rig time (calib::Sensor).
  static Result<std::unique_ptr<FrameSynchronizer>> Create(std::vector<int64_t> time_offsets_ns,
                                                           const FrameSynchronizerOptions& options);

  // A frame from bar frame.sensor_index, arrived at `arrival_ns` (steady clock, ns).
  void Push(Frame frame, int64_t arrival_ns);
  // Runs the watchdog and returns the sets ready at `now_ns`.
  std::vector<SyncedSet> Poll(int64_t now_ns);
  // Emits every open set (end of stream).
  std::vector<SyncedSet> Flush();
  std::vector<SyncEvent> TakeEvents();

  int bars() const { return static_cast<int>(offsets_.size()); }
  BarSyncStatus status(int bar) const;
  int64_t sets_emitted() const;

 private:
  struct OpenSet {
    int64_t first_arrival_ns = 0;
    std::vector<Frame> frames;
  };
  FrameSynchronizer(std::vector<int64_t> offsets, const FrameSynchronizerOptions& options);
  bool Complete(const OpenSet& s) const;
  SyncedSet Emit(int64_t slot, OpenSet s, int64_t now_ns);
  void EmitThrough(int64_t slot, int64_t now_ns, std::vector<SyncedSet>* out);
  void Watchdog(int64_t now_ns);
  int64_t RefOf(int64_t slot) const { return grid_ns_ + (slot - grid_slot_) * period_; }

  mutable std::mutex mu_;
  std::vector<int64_t> offsets_;
  FrameSynchronizerOptions options_;
  int64_t period_ = 0;
  int64_t tolerance_ = 0;
  int64_t lost_threshold_ = 0;
  bool have_grid_ = false;
  int64_t grid_ns_ = 0;
  int64_t grid_slot_ = 0;
  int64_t last_emitted_slot_ = INT64_MIN;
  bool started_ = false;
  int64_t start_ns_ = 0;
  std::vector<SyncedSet> ready_;  // emitted by Push, handed out by Poll
  int64_t next_index_ = 0;
  std::map<int64_t, OpenSet> open_;
  std::vector<BarSyncStatus> bars_;
  std::vector<SyncEvent> events_;
};

}  // namespace holocap::capture
