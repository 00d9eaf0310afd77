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
#include "core/camera_model.h"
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

// BuildViews' reusable per-view state, kept so that a steady stream of frames allocates nothing:
// upload buffers and the host undistortion maps. Readers of DeviceViews can ignore it.
struct ViewStaging {
  cl::Buffer<cl_ushort> counts;               // level-0 depth counts as uploaded (masked, undistorted)
  cl::Buffer<cl_uchar> rgb;                   // colour as uploaded: R, G, B bytes per pixel, undistorted
  cl::Buffer<cl::CameraParams> color_camera;  // the colour camera (pinhole) for register_color
  cl::CameraParams color_params{};            // host copy of color_camera
  CameraModel depth_map_camera;               // the camera `depth_map` was built for
  UndistortMap depth_map;
  CameraModel color_map_camera;
  UndistortMap color_map;
  DepthImage host_depth;                      // masked / undistorted depth before upload
  Mask host_silhouette;                       // the mask as 0/1, undistorted, before upload
  ColorImage host_color;                      // undistorted colour before upload
};

struct DeviceView {
  int sensor_index = 0;                        // index into Rig::sensors
  Transform world_T_depth = Transform::Identity();
  bool has_color = false;                      // the frame carried a colour image
  cl::Buffer<cl_uint> color;                   // level-0 colour registered to depth: 0xAABBGGRR (R in the low byte); A = 255 valid, 0 none
  // Level-0 foreground silhouette, 1 where the frame's mask marks the subject (undistorted as the
  // depth is), 0 elsewhere. Only when the frame carried a mask and options.use_masks: it tells
  // background from missing returns on the subject (dropouts, grazing incidence), which depth
  // alone cannot; solver's visual-hull term reads it.
  bool has_silhouette = false;
  cl::Buffer<cl_uchar> silhouette;
  std::array<ViewLevel, kPyramidLevels> levels;
  ViewStaging staging;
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
  // Pyramid: a coarse pixel averages the valid depths of its 2×2 block that lie within this of the
  // block's nearest depth (3σ_d), so it never blends across a depth edge.
  float pyramid_max_delta_m = 0.06f;
  // kInvalidArgument naming the field when a value is not finite or out of its range.
  Status Validate() const;
};

// The 3×4 float matrix of `t` as three rows (the translation in .w), the kernels' transform layout.
std::array<cl_float4, 3> TransformRows(const Transform& t);

// Uploads and preprocesses every frame of `frame_set` into `views` (buffers reused when sizes
// match). Depth with lens distortion is undistorted on the host by nearest-neighbour remap (never
// interpolated across edges), so the device model is pure pinhole. Pixels outside the sensor's
// range_m are invalid.
//
// Host side, per frame: the mask (when present and options.use_masks) zeroes depth outside it, in
// the captured image; then depth and colour are undistorted (RemapDepthNearest; colour by the same
// nearest lookup) when their cameras have distortion. All uploads are enqueued first, then every
// kernel of every view (fusion/kernels/build_views.cl), with no host wait between kernels and no
// Finish: the results are ready for any later command on registry.context()'s in-order queue
// (a blocking Read waits for them); call Finish() before timing.
// Level-0 `color` and the intensity are 0 everywhere when a frame has no colour image.
// Errors: kInvalidArgument (options, a sensor index outside the rig, a depth/colour/mask whose size
// does not match the rig, a non-positive depth unit), kNotFound (kernels missing from the
// registry: it must hold fusion::EmbeddedKernels()), kDeviceError.
[[nodiscard]] Status BuildViews(cl::ProgramRegistry& registry, const capture::FrameSet& frame_set,
                                const calib::Rig& rig, const BuildViewsOptions& options, DeviceViews* views);

}  // namespace holocap::fusion
