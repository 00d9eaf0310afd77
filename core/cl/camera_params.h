// Host twin of CameraParams in core/cl/kernels/camera.clh.
#pragma once

#include <limits>

#include "core/camera_model.h"
#include "core/cl/opencl.h"

namespace holocap::cl {

struct CameraParams {
  cl_float fx, fy, cx, cy;
  cl_int width, height;
  cl_float unit_m;
  cl_float min_depth_m;
  cl_float max_depth_m;
  cl_float pad0, pad1, pad2;
};
static_assert(sizeof(CameraParams) == 48, "must match CameraParams in camera.clh");

// From a distortion-free camera. `unit_m` and the range apply to depth images.
inline CameraParams MakeCameraParams(const CameraModel& cam, double unit_m, double min_depth_m = 0.0,
                                     double max_depth_m = std::numeric_limits<float>::max()) {
  CameraParams p{};
  p.fx = static_cast<cl_float>(cam.fx);
  p.fy = static_cast<cl_float>(cam.fy);
  p.cx = static_cast<cl_float>(cam.cx);
  p.cy = static_cast<cl_float>(cam.cy);
  p.width = cam.width;
  p.height = cam.height;
  p.unit_m = static_cast<cl_float>(unit_m);
  p.min_depth_m = static_cast<cl_float>(min_depth_m);
  p.max_depth_m = static_cast<cl_float>(max_depth_m);
  return p;
}

// One pyramid level down: half the size, focal lengths halved, and the principal point mapped so
// that a coarse pixel centre sits at the centre of its 2×2 fine block (c' = (c + 0.5)/2 − 0.5).
// BuildViews' pyramids and the raycast pyramids use it, so their cameras agree exactly.
inline CameraParams HalveCamera(const CameraParams& fine) {
  CameraParams c = fine;
  c.width = fine.width / 2;
  c.height = fine.height / 2;
  c.fx = fine.fx * 0.5f;
  c.fy = fine.fy * 0.5f;
  c.cx = (fine.cx + 0.5f) * 0.5f - 0.5f;
  c.cy = (fine.cy + 0.5f) * 0.5f - 0.5f;
  return c;
}

}  // namespace holocap::cl
