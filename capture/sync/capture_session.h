// Live capture: one reader thread per SensorSource pushes frames into a FrameSynchronizer; Run()
// polls it on the calling thread and hands out frame sets, sync events and a per-second summary
// per bar (fps, drops, sync offset, state, source health). `holocap capture` is a thin wrapper.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto session, CaptureSession::Create(rig, std::move(sources), {}));
//   HOLOCAP_RETURN_IF_ERROR(session->Run({.on_set = [&](SyncedSet&& s) { recorder->Submit(std::move(s.set)); }}));
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "calib/rig.h"
#include "capture/source/sensor_source.h"
#include "capture/sync/frame_synchronizer.h"

namespace holocap::capture {

struct CaptureSessionOptions {
  FrameSynchronizerOptions sync;
  std::chrono::milliseconds read_timeout{10};  // how long a reader thread waits in one Read()
  int64_t max_sets = -1;                       // stop after this many frame sets (-1: no limit)
  double max_seconds = -1;                     // stop after this long (-1: no limit)
  double stats_interval_s = 1.0;
};

struct BarLiveStats {
  std::string id;
  double fps = 0;             // frames pushed per second over the last interval
  int64_t frames = 0;         // pushed in total
  int64_t missing = 0;        // sets without this bar while it was admitted
  int64_t excluded = 0;       // sets without this bar while it was out of sync or silent
  int64_t offset_ns = 0;      // latest sync offset
  BarState state = BarState::kWaiting;
  SourceHealth health;
};

struct CaptureCallbacks {
  std::function<void(SyncedSet&&)> on_set;
  std::function<void(const SyncEvent&)> on_event;
  std::function<void(const std::vector<BarLiveStats>&, int64_t sets)> on_stats;
};

class CaptureSession {
 public:
  static Result<std::unique_ptr<CaptureSession>> Create(const calib::Rig& rig,
                                                        std::vector<std::unique_ptr<SensorSource>> sources,
                                                        const CaptureSessionOptions& options);
  ~CaptureSession();

  // Starts the sources and runs until max_sets, max_seconds, Stop(), the end of every source, or
  // a source error (returned, naming its URI). Callbacks run on this thread.
  Status Run(const CaptureCallbacks& callbacks);
  // Thread-safe; Run() returns soon after.
  void Stop();
  std::vector<BarLiveStats> Stats() const;
  const FrameSynchronizer& synchronizer() const { return *sync_; }
  // Steady-clock ns, the clock of arrival times and events.
  static int64_t NowNs();

 private:
  CaptureSession() = default;
  void ReadLoop(int bar);

  calib::Rig rig_;
  std::vector<std::unique_ptr<SensorSource>> sources_;
  CaptureSessionOptions options_;
  std::unique_ptr<FrameSynchronizer> sync_;
  std::vector<std::thread> readers_;
  std::atomic<bool> stop_{false};
  std::atomic<int> ended_{0};
  mutable std::mutex mu_;
  std::condition_variable cv_;
  bool pushed_ = false;
  Status reader_error_;
  std::vector<int64_t> excluded_;   // per bar
  std::vector<int64_t> last_frames_;
  std::vector<double> fps_;
};

}  // namespace holocap::capture
