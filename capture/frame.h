// What capture hands to reconstruction: one frame per sensor, grouped into frame sets.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/image.h"

namespace holocap::capture {

struct Frame {
  int sensor_index = 0;   // index into Rig::sensors
  int64_t stamp_ns = 0;   // the sensor's own capture time
  DepthImage depth;       // counts + unit_m; 0 = no data
  ColorImage color;       // 8-bit sRGB; may be empty when the sensor has no colour for this frame
  Mask mask;              // optional foreground mask (depth resolution); empty = none
};

// The frames of all sensors for one rig instant. A dropped frame is simply absent.
struct FrameSet {
  int64_t index = 0;        // frame number in the sequence
  int64_t rig_time_ns = 0;
  std::vector<Frame> frames;

  const Frame* ForSensor(int sensor_index) const {
    for (const Frame& f : frames)
      if (f.sensor_index == sensor_index) return &f;
    return nullptr;
  }
};

}  // namespace holocap::capture
