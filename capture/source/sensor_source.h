// One sensor bar's input: its depth stream and (optionally) its colour stream, delivered as
// capture::Frame values with the sensor's own capture time, plus health counters. Sources are
// named by URI in rig.yaml's per-sensor `source:` map (capture/source/capture_rig.h,
// docs/formats.md "rig.yaml source"): replay:<seq dir>, sim:<config.yaml>, aravis:<device-id>,
// usb:<vid>:<pid>[:<serial>].
//
// Threading: one thread reads one source (Read() is not called concurrently on one object);
// health() may be called from any thread.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SensorSource> src, OpenSensorSource(spec, rig, 0, &context));
//   HOLOCAP_RETURN_IF_ERROR(src->Start());
//   HOLOCAP_ASSIGN_OR_RETURN(SourceRead r, src->Read(std::chrono::milliseconds(100)));
//   if (r.outcome == ReadOutcome::kFrame) Use(r.frame);
#pragma once

#include <chrono>
#include <cstdint>
#include <map>
#include <string>

#include "capture/frame.h"
#include "core/status.h"

namespace holocap::capture {

enum class ReadOutcome {
  kFrame,         // `frame` holds the next frame
  kTimeout,       // nothing arrived within the timeout (the watchdog decides what that means)
  kEndOfStream,   // a finite source (replay, sim with `frames`) has no more frames
  kDisconnected,  // the device went away; the source keeps trying to reconnect on later Read()s
};

struct SourceRead {
  ReadOutcome outcome = ReadOutcome::kTimeout;
  Frame frame;
};

// Counters a source keeps about itself. Device-specific counters (Aravis stream statistics,
// USB transfer errors) go in `counters` under their library's names.
struct SourceHealth {
  int64_t frames = 0;        // frames delivered by Read()
  int64_t incomplete = 0;    // frames the device delivered broken (missing packets, short transfer)
  int64_t disconnects = 0;   // times the device was lost
  int64_t reconnects = 0;    // times it came back
  bool connected = false;
  std::map<std::string, int64_t> counters;
};

class SensorSource {
 public:
  virtual ~SensorSource() = default;
  // Opens the device or files and starts streaming. kNotFound / kUnavailable naming the URI.
  virtual Status Start() = 0;
  virtual void Stop() = 0;
  // Waits at most `timeout` for the next frame. Expected trouble (timeouts, a lost device) is an
  // outcome, not an error; errors are for broken input (an undecodable replay file).
  virtual Result<SourceRead> Read(std::chrono::milliseconds timeout) = 0;
  virtual SourceHealth health() const = 0;
  // The URI it was opened from (depth URI, plus " + colour URI" when separate).
  virtual const std::string& uri() const = 0;
};

}  // namespace holocap::capture
