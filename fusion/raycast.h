// Raycast: vertex, normal, colour and intensity maps of the sparse TSDF seen from a pinhole camera
// (fusion/kernels/raycast.cl), with empty-space skipping over unallocated bricks; and the
// model-map pyramid that frame-to-model tracking (solver/align_rigid.h) reads.
//
// Example usage:
//   fusion::RaycastMaps model;                 // kept across frames: buffers are reused
//   HOLOCAP_RETURN_IF_ERROR(fusion::Raycast(registry, volume, live.levels[0].camera,
//                                           world_T_predicted, {}, &model));
//   std::array<fusion::RaycastMaps, fusion::kPyramidLevels> pyramid;
//   HOLOCAP_RETURN_IF_ERROR(fusion::BuildRaycastPyramid(registry, model, {}, &pyramid));
#pragma once

#include <array>

#include "core/cl/buffer.h"
#include "core/cl/camera_params.h"
#include "core/cl/depth_to_vertex.h"
#include "core/cl/program_registry.h"
#include "core/se3.h"
#include "fusion/device_views.h"
#include "fusion/tsdf_volume.h"

namespace holocap::fusion {

struct RaycastOptions {
  // Ray range along the optical axis (metres): marching starts at depth min_depth_m and gives up
  // at max_depth_m.
  float min_depth_m = 0.1f;
  float max_depth_m = 8.0f;
  // Largest step inside allocated bricks, as a fraction of the truncation μ. Inside the band the
  // step is 0.8 · tsdf · μ clamped to [voxel, max_step_fraction · μ], so it falls to one voxel near
  // the surface. Unallocated bricks are crossed in one jump to their far face.
  float max_step_fraction = 0.8f;
  // kInvalidArgument naming the field.
  Status Validate() const;
};

// Maps of one camera, #height by #width, row-major, all in the CAMERA frame of `world_T_camera`
// (KinectFusion's model maps in the reference frame): a pixel is valid when vertex.w == 1, and then
// its normal is valid too (the normalised TSDF gradient, central differences of trilinear samples one
// voxel apart, pointing towards free space, i.e. to the camera for a front face). Invalid pixels are
// all zero. Colour is the trilinear voxel colour 0xAABBGGRR and intensity its luminance
// 0.299 R + 0.587 G + 0.114 B in (0, 1] (as BuildViews' intensity), both 0 where a corner voxel has no
// colour.
struct RaycastMaps {
  int width = 0;
  int height = 0;
  cl::CameraParams camera{};                    // host copy (pinhole)
  cl::Buffer<cl::CameraParams> camera_buffer;   // the same on the device
  Transform world_T_camera = Transform::Identity();
  cl::Buffer<cl::Float4> vertex;                // metres, camera frame
  cl::Buffer<cl::Float4> normal;                // unit, camera frame
  cl::Buffer<cl_uint> color;
  cl::Buffer<cl_float> intensity;
  cl::Buffer<cl_int2> ray_range;                // scratch: per 8×8 tile [z_near, z_far] as float bits
};

// Casts one ray per pixel of `camera` from `world_T_camera` through `volume` (registry must hold
// fusion::EmbeddedKernels()). A first pass (brick_ray_ranges) projects every allocated brick into
// the camera and keeps, per 8×8 pixel tile, the depth range the bricks covering it span, so a ray
// starts just before the first allocated brick it can meet and tiles with none are not marched
// (InfiniTAM's expected-depth ranges; the result is the same as marching from min_depth_m). The ray skips unallocated bricks a whole brick at a time, steps as
// documented in RaycastOptions inside allocated ones, samples the TSDF trilinearly from voxels with
// weight > 0 only (a sample touching an unobserved voxel counts as no data), and stops at the
// first +→− zero crossing, located by linear interpolation plus one regula-falsi step. A −→+
// crossing (a back face) ends the ray without a hit. Enqueues only; results are ready for later
// commands on the registry's in-order queue. Buffers in `out` are reused when the size matches.
// Errors: kInvalidArgument (options, a non-positive camera size or focal length, a non-rigid pose),
// kNotFound (kernels missing), kDeviceError.
[[nodiscard]] Status Raycast(cl::ProgramRegistry& registry, const TsdfVolume& volume,
                             const cl::CameraParams& camera, const Transform& world_T_camera,
                             const RaycastOptions& options, RaycastMaps* out);

struct RaycastPyramidOptions {
  // A coarse pixel averages the valid pixels of its 2×2 block within this depth of the nearest.
  float max_delta_m = 0.06f;
};

// Level 0 is a copy of `fine` (the same device buffers, no copy); level l+1 halves level l on the
// device with intrinsics halved as BuildViews does (cx' = (cx + 0.5)/2 − 0.5), so the pyramid's
// cameras equal the live DeviceView's. Errors: kInvalidArgument (empty maps), kDeviceError.
[[nodiscard]] Status BuildRaycastPyramid(cl::ProgramRegistry& registry, const RaycastMaps& fine,
                                         const RaycastPyramidOptions& options,
                                         std::array<RaycastMaps, kPyramidLevels>* pyramid);

}  // namespace holocap::fusion
