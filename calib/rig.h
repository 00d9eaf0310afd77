// The studio rig: every sensor bar's depth and colour cameras and where they stand.
// Read and written as rig.yaml (calib/rig_io.h; the format is docs/sequence-format.md).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/camera_model.h"
#include "core/se3.h"
#include "core/status.h"

namespace holocap::calib {

struct Sensor {
  std::string id;      // [a-z0-9_-]+; also the sensor's folder name in a sequence
  std::string serial;  // device serial, e.g. "SIM-0000"

  CameraModel depth;          // depth camera intrinsics (OpenCV frame)
  double depth_unit_m = 0.001;  // metres per depth count
  double min_depth_m = 0.25;  // range_m[0]
  double max_depth_m = 5.0;   // range_m[1]

  CameraModel color;          // colour camera intrinsics

  Transform color_T_depth = Transform::Identity();  // depth-camera point → colour-camera frame
  Transform world_T_depth = Transform::Identity();  // depth-camera point → world
  int64_t time_offset_ns = 0;                       // added to the sensor's stamps to get rig time

  Transform world_T_color() const { return world_T_depth * color_T_depth.inverse(); }
};

struct Rig {
  std::vector<Sensor> sensors;

  // nullptr when absent.
  const Sensor* Find(const std::string& id) const;
  int IndexOf(const std::string& id) const;  // -1 when absent
  // Checks ids (pattern, uniqueness), intrinsics, rigid transforms and ranges.
  Status Validate() const;
};

}  // namespace holocap::calib
