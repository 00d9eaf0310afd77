// replay:<sequence dir>[?sensor=ID&realtime=1&rate=1&loop=0&<timing faults>]: one sensor of a
// recorded v1 sequence, frame after frame (a dropped cell of frames.csv is simply skipped, so
// the gap shows in the stamps). `sensor` defaults to the capture rig's sensor id. With `realtime`
// (default) frames are released at their recorded pace divided by `rate`; without it as fast as
// Read() is called. Timing faults (source_uri.h) shift the stamps for sync tests. The sequence's
// sensor must have the capture rig sensor's depth size, colour size and unit_m.
#pragma once

#include <chrono>
#include <memory>
#include <mutex>

#include "calib/rig.h"
#include "capture/sequence.h"
#include "capture/source/sensor_source.h"
#include "capture/source/source_uri.h"

namespace holocap::capture {

class ReplaySource final : public SensorSource {
 public:
  // kInvalidArgument for bad keys or a sensor that does not match; reader errors pass through.
  static Result<std::unique_ptr<ReplaySource>> Open(const SourceUri& uri, const calib::Sensor& sensor, int sensor_index);

  Status Start() override;
  void Stop() override {}
  Result<SourceRead> Read(std::chrono::milliseconds timeout) override;
  SourceHealth health() const override;
  const std::string& uri() const override { return uri_.text; }

 private:
  SourceUri uri_;
  std::unique_ptr<SequenceReader> reader_;
  int replay_sensor_ = 0;   // index in the replayed sequence
  int sensor_index_ = 0;    // index in the capture rig
  double unit_m_ = 0.001;
  bool realtime_ = true;
  double rate_ = 1.0;
  bool loop_ = false;
  TimingFaults faults_;
  int64_t next_row_ = 0;
  int64_t emitted_ = 0;       // frames delivered, the fault's frame counter
  int64_t loop_shift_ns_ = 0; // added to stamps after each loop so time keeps increasing
  int64_t first_stamp_ = 0;
  int64_t fault_base_ns_ = 0;
  std::chrono::steady_clock::time_point start_;
  mutable std::mutex mu_;
  SourceHealth health_;
};

}  // namespace holocap::capture
