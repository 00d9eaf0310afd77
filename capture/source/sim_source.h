// sim:<config.yaml>[?realtime=1&<timing faults>]: one sensor of a StudioSimulator take rendered
// live. Every sensor whose source names the same config shares one simulator (SimHub), which
// renders each frame set once for all of them. Config keys (all optional):
//   subject: cesiumman     (subject spec, capture/simulator/subject.h)
//   fps: 30, seed: 1, frames: -1 (endless), jitter_ns: 0, drop_rate: 0, sensor_noise: true,
//   render_floor: true, threads: 0
// With `realtime` (default) frame f is released at start + f / fps; without it at once.
#pragma once

#include <chrono>
#include <deque>
#include <filesystem>
#include <memory>
#include <mutex>

#include "calib/rig.h"
#include "capture/simulator/studio_simulator.h"
#include "capture/source/sensor_source.h"
#include "capture/source/source_uri.h"

namespace holocap::capture {

class SimHub {
 public:
  // Loads the config and builds the simulator over `rig` (the capture rig). Errors name the file.
  static Result<std::shared_ptr<SimHub>> Create(const std::string& config_path, const calib::Rig& rig,
                                                const std::filesystem::path& source_dir);
  // Sensor `sensor`'s frame `frame`: kFrame, or kTimeout when the simulator dropped it, or
  // kEndOfStream past `frames`.
  Result<SourceRead> Get(int64_t frame, int sensor);
  double fps() const { return fps_; }
  std::chrono::steady_clock::time_point start() const { return start_; }
  void MarkStarted();

 private:
  std::mutex mu_;
  std::unique_ptr<StudioSimulator> sim_;
  double fps_ = 30;
  int64_t frames_ = -1;
  bool started_ = false;
  std::chrono::steady_clock::time_point start_;
  std::deque<std::pair<int64_t, FrameSet>> cache_;  // the last few rendered frame sets
};

class SimSource final : public SensorSource {
 public:
  static Result<std::unique_ptr<SimSource>> Open(const SourceUri& uri, std::shared_ptr<SimHub> hub, int sensor_index);

  Status Start() override;
  void Stop() override {}
  Result<SourceRead> Read(std::chrono::milliseconds timeout) override;
  SourceHealth health() const override;
  const std::string& uri() const override { return uri_.text; }

 private:
  SourceUri uri_;
  std::shared_ptr<SimHub> hub_;
  int sensor_index_ = 0;
  bool realtime_ = true;
  TimingFaults faults_;
  int64_t next_frame_ = 0;
  int64_t fault_base_ns_ = 0;
  mutable std::mutex mu_;
  SourceHealth health_;
};

}  // namespace holocap::capture
