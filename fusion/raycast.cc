// Raycast and BuildRaycastPyramid: launchers of fusion/kernels/raycast.cl. See fusion/raycast.h.
#include "fusion/raycast.h"

#include <fmt/format.h>

#include <cmath>
#include <limits>

#include "core/cl/kernel_args.h"

namespace holocap::fusion {
namespace {

constexpr int kRangeTile = 8;  // RANGE_TILE in kernels/raycast.cl

template <class T>
Status Ensure(const cl::Context& ctx, size_t n, cl::Buffer<T>* b) {
  if (b->count() == n) return OkStatus();
  HOLOCAP_ASSIGN_OR_RETURN(*b, cl::Buffer<T>::Create(ctx, n));
  return OkStatus();
}

// (Re)allocates the maps of `out` for `camera` and uploads the camera.
Status PrepareMaps(const cl::Context& ctx, const cl::CameraParams& camera, RaycastMaps* out) {
  const size_t n = static_cast<size_t>(camera.width) * camera.height;
  HOLOCAP_RETURN_IF_ERROR(Ensure(ctx, n, &out->vertex));
  HOLOCAP_RETURN_IF_ERROR(Ensure(ctx, n, &out->normal));
  HOLOCAP_RETURN_IF_ERROR(Ensure(ctx, n, &out->color));
  HOLOCAP_RETURN_IF_ERROR(Ensure(ctx, n, &out->intensity));
  HOLOCAP_RETURN_IF_ERROR(Ensure(ctx, 1, &out->camera_buffer));
  out->width = camera.width;
  out->height = camera.height;
  out->camera = camera;
  return out->camera_buffer.Write(ctx, std::span<const cl::CameraParams>(&camera, 1));
}

}  // namespace

Status RaycastOptions::Validate() const {
  if (!std::isfinite(min_depth_m) || !(min_depth_m > 0.0f))
    return InvalidArgumentError(fmt::format("RaycastOptions.min_depth_m = {}: must be a positive depth in metres",
                                            min_depth_m));
  if (!std::isfinite(max_depth_m) || !(max_depth_m > min_depth_m))
    return InvalidArgumentError(fmt::format("RaycastOptions.max_depth_m = {}: must be finite and above min_depth_m ({})",
                                            max_depth_m, min_depth_m));
  if (!std::isfinite(max_step_fraction) || !(max_step_fraction > 0.0f) || max_step_fraction > 1.0f)
    return InvalidArgumentError(fmt::format(
        "RaycastOptions.max_step_fraction = {}: must be in (0, 1] (a step over μ could jump a surface)",
        max_step_fraction));
  return OkStatus();
}

Status Raycast(cl::ProgramRegistry& registry, const TsdfVolume& volume, const cl::CameraParams& camera,
               const Transform& world_T_camera, const RaycastOptions& options, RaycastMaps* out) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (out == nullptr) return InvalidArgumentError("Raycast: `out` is null");
  if (camera.width <= 0 || camera.height <= 0 || !(camera.fx > 0) || !(camera.fy > 0) ||
      !std::isfinite(camera.cx) || !std::isfinite(camera.cy))
    return InvalidArgumentError(fmt::format("Raycast: camera {}x{} fx={} fy={} cx={} cy={} is not a valid pinhole camera",
                                            camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy));
  if (!world_T_camera.matrix().allFinite() || !IsRigid(world_T_camera.matrix(), 1e-4))
    return InvalidArgumentError("Raycast: world_T_camera is not a finite rigid transform");
  const cl::Context& ctx = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel k, registry.GetKernel("raycast"));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel ranges, registry.GetKernel("raycast", "brick_ray_ranges", {}));
  HOLOCAP_RETURN_IF_ERROR(PrepareMaps(ctx, camera, out));
  out->world_T_camera = world_T_camera;

  const Eigen::Matrix4f m = world_T_camera.matrix().cast<float>();
  const cl_float4 r0 = {{m(0, 0), m(0, 1), m(0, 2), m(0, 3)}};
  const cl_float4 r1 = {{m(1, 0), m(1, 1), m(1, 2), m(1, 3)}};
  const cl_float4 r2 = {{m(2, 0), m(2, 1), m(2, 2), m(2, 3)}};
  const Eigen::Matrix4f mi = world_T_camera.inverse().matrix().cast<float>();
  const cl_float4 c0 = {{mi(0, 0), mi(0, 1), mi(0, 2), mi(0, 3)}};
  const cl_float4 c1 = {{mi(1, 0), mi(1, 1), mi(1, 2), mi(1, 3)}};
  const cl_float4 c2 = {{mi(2, 0), mi(2, 1), mi(2, 2), mi(2, 3)}};

  // Ray ranges per 8×8 tile from every allocated brick (no host wait: the in-order queue orders it
  // before the march).
  const cl_int tiles_x = (camera.width + kRangeTile - 1) / kRangeTile;
  const cl_int tiles_y = (camera.height + kRangeTile - 1) / kRangeTile;
  HOLOCAP_RETURN_IF_ERROR(Ensure(ctx, static_cast<size_t>(tiles_x) * tiles_y, &out->ray_range));
  const cl_int2 empty = {{std::numeric_limits<cl_int>::max(), 0}};
  HOLOCAP_RETURN_IF_ERROR(out->ray_range.Fill(ctx, empty));
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(ranges, volume.brick_coords().get(), volume.counters().get(),
                                            volume.params_buffer().get(), out->camera_buffer.get(), c0, c1, c2,
                                            options.min_depth_m, tiles_x, tiles_y, out->ray_range.get()));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(
      ranges, ::cl::NullRange, ::cl::NDRange(static_cast<size_t>(volume.params().capacity)))));
  const float voxel_m = volume.params().voxel_m;
  const float max_step_m = std::max(voxel_m, options.max_step_fraction * volume.params().truncation_m);
  // Enough steps to cross the whole range one voxel at a time, plus one skip per brick crossed.
  const double range_m = options.max_depth_m - options.min_depth_m;
  const int max_steps = static_cast<int>(std::min(1e7, range_m / voxel_m * 2.0 + 64.0));
  int a = 0;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, volume.hash_keys().get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, volume.hash_values().get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, volume.voxels().get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, volume.params_buffer().get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, out->camera_buffer.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, r0)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, r1)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, r2)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, options.min_depth_m)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, options.max_depth_m)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, max_step_m)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, static_cast<cl_int>(max_steps))));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, out->ray_range.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, tiles_x)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, out->vertex.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, out->normal.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, out->color.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, out->intensity.get())));
  return HOLOCAP_CL(
      ctx.queue().enqueueNDRangeKernel(k, ::cl::NullRange, ::cl::NDRange(camera.width, camera.height)));
}

Status BuildRaycastPyramid(cl::ProgramRegistry& registry, const RaycastMaps& fine,
                           const RaycastPyramidOptions& options, std::array<RaycastMaps, kPyramidLevels>* pyramid) {
  if (pyramid == nullptr) return InvalidArgumentError("BuildRaycastPyramid: `pyramid` is null");
  if (fine.width <= 0 || fine.height <= 0 || fine.vertex.count() == 0)
    return InvalidArgumentError("BuildRaycastPyramid: the fine maps are empty; call Raycast first");
  if (!std::isfinite(options.max_delta_m) || !(options.max_delta_m > 0))
    return InvalidArgumentError(fmt::format("RaycastPyramidOptions.max_delta_m = {}: must be positive",
                                            options.max_delta_m));
  const cl::Context& ctx = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel k, registry.GetKernel("raycast", "downsample_raycast_maps", {}));
  (*pyramid)[0] = fine;
  for (int l = 1; l < kPyramidLevels; ++l) {
    const RaycastMaps& f = (*pyramid)[l - 1];
    RaycastMaps& c = (*pyramid)[l];
    const cl::CameraParams cam = cl::HalveCamera(f.camera);
    if (cam.width <= 0 || cam.height <= 0)
      return InvalidArgumentError(fmt::format("BuildRaycastPyramid: {}x{} is too small for {} levels", fine.width,
                                              fine.height, kPyramidLevels));
    // Level 0 shares the caller's buffers; coarser levels must own theirs.
    if (c.vertex.mem() == fine.vertex.mem()) c = RaycastMaps{};
    HOLOCAP_RETURN_IF_ERROR(PrepareMaps(ctx, cam, &c));
    c.world_T_camera = fine.world_T_camera;
    int a = 0;
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, f.vertex.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, f.normal.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, f.color.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, f.intensity.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, static_cast<cl_int>(f.width))));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, static_cast<cl_int>(f.height))));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, static_cast<cl_int>(c.width))));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, static_cast<cl_int>(c.height))));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, options.max_delta_m)));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, c.vertex.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, c.normal.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, c.color.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(a++, c.intensity.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(
        ctx.queue().enqueueNDRangeKernel(k, ::cl::NullRange, ::cl::NDRange(c.width, c.height))));
  }
  return OkStatus();
}

}  // namespace holocap::fusion
