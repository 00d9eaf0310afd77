// Small synthetic sequences for the capture tests.
#pragma once

#include <filesystem>
#include <random>

#include "calib/rig.h"
#include "capture/frame.h"
#include "capture/sequence.h"
#include "core/se3.h"

namespace holocap::capture::testing_support {

inline calib::Rig SmallRig() {
  calib::Rig rig;
  for (int i = 0; i < 2; ++i) {
    calib::Sensor s;
    s.id = "bar" + std::to_string(i);
    s.serial = "SIM-000" + std::to_string(i);
    s.depth = CameraModel::Pinhole(32, 24, 30, 30, 15.5, 11.5);
    s.color = CameraModel::Pinhole(40, 30, 38, 38, 19.5, 14.5);
    s.depth_unit_m = 0.001;
    s.world_T_depth = MakeTransform({0, 0.5 * i, 0}, {i * 1.0, 1.2, -2});
    rig.sensors.push_back(s);
  }
  return rig;
}

// Random depth/colour/mask for sensor `s` at frame `f` (deterministic per seed).
inline Frame RandomFrame(const calib::Rig& rig, int s, int64_t f, bool with_mask) {
  std::mt19937 prng(static_cast<unsigned>(1000 * f + s + 1));
  const calib::Sensor& sensor = rig.sensors[s];
  Frame frame;
  frame.sensor_index = s;
  frame.stamp_ns = 1'000'000'000 + f * 33'333'333 + s * 17;
  frame.depth.unit_m = sensor.depth_unit_m;
  frame.depth.counts = Image<uint16_t>(sensor.depth.width, sensor.depth.height);
  for (uint16_t& c : frame.depth.counts.pixels()) c = static_cast<uint16_t>(prng());  // full 16-bit range
  frame.color = ColorImage(sensor.color.width, sensor.color.height);
  for (Rgb8& c : frame.color.pixels()) c = {uint8_t(prng()), uint8_t(prng()), uint8_t(prng())};
  if (with_mask) {
    frame.mask = Mask(sensor.depth.width, sensor.depth.height);
    for (uint8_t& m : frame.mask.pixels()) m = prng() % 2 ? 255 : 0;
  }
  return frame;
}

// Frame 1 drops sensor 1; sensor 0 has masks.
inline std::vector<FrameSet> SmallFrameSets(const calib::Rig& rig, int frames = 3) {
  std::vector<FrameSet> sets;
  for (int f = 0; f < frames; ++f) {
    FrameSet set;
    set.index = f;
    set.rig_time_ns = 1'000'000'000 + f * 33'333'333;
    for (int s = 0; s < 2; ++s)
      if (!(f == 1 && s == 1)) set.frames.push_back(RandomFrame(rig, s, f, s == 0));
    sets.push_back(std::move(set));
  }
  return sets;
}

inline Status WriteSmallSequence(const std::filesystem::path& dir, int frames = 3) {
  const calib::Rig rig = SmallRig();
  SequenceInfo info;
  info.name = "small";
  info.fps = 30;
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SequenceWriter> writer, SequenceWriter::Create(dir, info, rig));
  for (const FrameSet& set : SmallFrameSets(rig, frames)) HOLOCAP_RETURN_IF_ERROR(writer->WriteFrameSet(set));
  return writer->Finish();
}

}  // namespace holocap::capture::testing_support
