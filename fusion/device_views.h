// DeviceViews: the per-sensor device images every later stage reads (algorithm.md §2.1):
// undistorted, bilateral-filtered depth, vertex and normal maps with validity, 3-level pyramids,
// colour registered to the depth pixels, and intensity with its gradient for photometric terms.
//
// Example usage:
//   fusion::DeviceViews views;                       // kept across frames: buffers are reused
//   HOLOCAP_RETURN_IF_ERROR(fusion::BuildViews(registry, frame_set, rig, {}, &views));
//   const fusion::ViewLevel& fine = views.views[0].levels[0];
#pragma once

#include <array>
#include <vector>

#include "calib/rig.h"
#include "capture/frame.h"
#include "core/cl/buffer.h"
#include "core/cl/camera_params.h"
#include "core/cl/depth_to_vertex.h"
#include "core/cl/program_registry.h"
#include "core/se3.h"

namespace holocap::fusion {

inline constexpr int kPyramidLevels = 3;

// One pyramid level of one view. All images are #height by #width, row-major, in the depth
// camera's frame; level l has half the size of level l−1 (rounded down) and halved intrinsics
// (cx' = (cx + 0.5)/2 − 0.5).
struct ViewLevel {
  int width = 0;
  int height = 0;
  cl::CameraParams camera{};                 // host copy of this level's intrinsics
  cl::Buffer<cl::CameraParams> camera_buffer;  // the same, on the device (1 element)
  cl::Buffer<cl_float> depth_m;              // filtered depth in metres; 0 = invalid
  cl::Buffer<cl::Float4> vertex;             // (x, y, z, 1) metres, or (0, 0, 0, 0) invalid
  cl::Buffer<cl::Float4> normal;             // (nx, ny, nz, 1) unit, facing the camera, or 0 invalid
  cl::Buffer<cl_float> intensity;            // luminance in [0, 1] at depth pixels; 0 where no colour
  cl::Buffer<cl_float> gradient;             // 2 floats per pixel: dI/du, dI/dv (per pixel)
};

struct DeviceView {
  int sensor_index = 0;                        // index into Rig::sensors
  Transform world_T_depth = Transform::Identity();
  cl::Buffer<cl_uint> color;                   // level-0 colour registered to depth: 0xAABBGGRR (R in the low byte); A = 255 valid, 0 none
  std::array<ViewLevel, kPyramidLevels> levels;
};

struct DeviceViews {
  std::vector<DeviceView> views;  // one per present frame of the frame set
};

struct BuildViewsOptions {
  bool bilateral = true;
  float bilateral_sigma_range_m = 0.02f;  // σ_d (algorithm.md §2.1, F4D)
  float bilateral_sigma_space_px = 2.0f;  // σ_s
  float bilateral_max_delta_m = 0.04f;    // neighbours further than this are ignored
  int bilateral_radius_px = 2;            // 5×5 window
  // Normals: central difference when |d_l − d_r| < 4 cm, else one-sided when < 2 cm, else invalid.
  float normal_central_max_delta_m = 0.04f;
  float normal_one_sided_max_delta_m = 0.02f;
  bool use_masks = true;  // drop depth outside the foreground mask when a mask is present
  Status Validate() const;
};

// Uploads and preprocesses every frame of `frame_set` into `views` (buffers reused when sizes
// match). Depth with lens distortion is undistorted on the host by nearest-neighbour remap (never
// interpolated across edges), so the device model is pure pinhole. Pixels outside the sensor's
// range_m are invalid.
// Errors: kInvalidArgument (options, a frame whose size does not match the rig), kDeviceError.
[[nodiscard]] Status BuildViews(cl::ProgramRegistry& registry, const capture::FrameSet& frame_set,
                                const calib::Rig& rig, const BuildViewsOptions& options, DeviceViews* views);

}  // namespace holocap::fusion
