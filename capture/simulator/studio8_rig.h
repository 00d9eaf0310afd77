// The default simulated studio, built in code: configs/rig/studio8.yaml and
// configs/rig/studio8-small.yaml hold the same numbers (a test checks that they agree).
//
// 8 sensor bars bar0..bar7 on a ring of radius 2 m at azimuths k·45° (bar0 on +z), at heights
// 0.9, 2.0, 1.3, 1.7, 0.9, 2.0, 1.3, 1.7 m, each looking at the stage centre (0, 1, 0) with its
// image x axis horizontal. Depth 640x576, fx = fy = 504, principal point (320, 288), 1 mm units,
// range 0.25–5 m; colour 1280x720, fx = fy = 900, principal point (640, 360); the colour camera
// sits 3.2 cm along the depth camera's −x (color_T_depth translates by +0.032 m in x). No lens
// distortion, no time offsets. The small variant halves the depth and colour images (320x288,
// 640x360) and their intrinsics, for the embedded sample.
#pragma once

#include <Eigen/Core>

#include "calib/rig.h"
#include "core/se3.h"

namespace holocap::capture {

enum class Studio8Size { kFull, kSmall };

calib::Rig MakeStudio8Rig(Studio8Size size = Studio8Size::kFull);

// world_T_camera of a camera at `eye` looking at `target` (OpenCV frame: z towards the target,
// x horizontal to the right, y down), for world +y up. `eye` must not be straight above or below
// `target`.
Transform LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target);

}  // namespace holocap::capture
