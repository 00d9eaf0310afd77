#include "fusion/integrate_volume.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cmath>

#include "core/cl/cl_status.h"
#include "core/cl/kernel_args.h"

namespace holocap::fusion {
namespace {

Status CheckView(const DeviceView& view, size_t index) {
  const ViewLevel& l = view.levels[0];
  const size_t n = static_cast<size_t>(l.width) * l.height;
  if (l.width <= 0 || l.height <= 0 || l.camera.width != l.width || l.camera.height != l.height)
    return InvalidArgumentError(fmt::format("IntegrateViews: view {} level 0 is {}x{} but its camera is {}x{}", index,
                                            l.width, l.height, l.camera.width, l.camera.height));
  if (l.depth_m.count() < n || l.normal.count() < n || l.camera_buffer.count() < 1)
    return InvalidArgumentError(fmt::format(
        "IntegrateViews: view {} lacks level-0 depth_m/normal/camera buffers of {} pixels (run BuildViews first)", index,
        n));
  if (view.has_color && view.color.count() < n)
    return InvalidArgumentError(fmt::format("IntegrateViews: view {} has_color but its colour buffer holds {} of {} pixels",
                                            index, view.color.count(), n));
  if (!IsRigid(view.world_T_depth.matrix()))
    return InvalidArgumentError(fmt::format("IntegrateViews: view {} world_T_depth is not rigid", index));
  return OkStatus();
}

}  // namespace

Status IntegrateOptions::Validate() const {
  if (!std::isfinite(free_space_weight) || free_space_weight < 0)
    return InvalidArgumentError(
        fmt::format("IntegrateOptions.free_space_weight = {}: must be finite and >= 0 (0.5 in algorithm.md §10.4)",
                    free_space_weight));
  if (!std::isfinite(incidence_ref) || !(incidence_ref > 0) || incidence_ref > 1)
    return InvalidArgumentError(
        fmt::format("IntegrateOptions.incidence_ref = {}: must be in (0, 1] (0.75 in §10.4)", incidence_ref));
  if (!std::isfinite(distance_ref_m) || !(distance_ref_m > 0))
    return InvalidArgumentError(
        fmt::format("IntegrateOptions.distance_ref_m = {}: must be a positive distance (1.2 m in §10.4)", distance_ref_m));
  if (allocation_stride < 1 || allocation_stride > 4)
    return InvalidArgumentError(fmt::format(
        "IntegrateOptions.allocation_stride = {}: must be 1 to 4 pixels (1 walks every pixel's band)",
        allocation_stride));
  return OkStatus();
}

Result<VolumeIntegrator> VolumeIntegrator::Create(cl::ProgramRegistry& registry, const TsdfVolume& volume) {
  VolumeIntegrator in;
  in.context_ = registry.context();
  if (!in.context_.info().int64_atomics)
    return DeviceError(fmt::format("OpenCL device '{}' lacks cl_khr_int64_base_atomics, needed by the TSDF hash",
                                   in.context_.info().name));
  HOLOCAP_ASSIGN_OR_RETURN(in.allocate_, registry.GetKernel("integrate_volume", "allocate_bricks", {}));
  HOLOCAP_ASSIGN_OR_RETURN(in.compact_, registry.GetKernel("integrate_volume", "compact_visible", {}));
  HOLOCAP_ASSIGN_OR_RETURN(in.observe_, registry.GetKernel("integrate_volume", "observation_weights", {}));
  HOLOCAP_ASSIGN_OR_RETURN(in.integrate_, registry.GetKernel("integrate_volume", "integrate_voxels", {}));
  in.hash_slots_ = volume.params().hash_mask + 1;
  HOLOCAP_ASSIGN_OR_RETURN(in.stamps_, cl::Buffer<cl_int>::Create(in.context_, in.hash_slots_));
  HOLOCAP_ASSIGN_OR_RETURN(in.visible_, cl::Buffer<cl_int>::Create(in.context_, in.hash_slots_));
  HOLOCAP_ASSIGN_OR_RETURN(in.visible_slots_, cl::Buffer<cl_int>::Create(in.context_, in.hash_slots_));
  HOLOCAP_ASSIGN_OR_RETURN(in.frame_counters_, cl::Buffer<cl_int>::Create(in.context_, 8));
  HOLOCAP_RETURN_IF_ERROR(in.stamps_.Fill(in.context_, -1));
  return in;
}

Status VolumeIntegrator::Integrate(const DeviceViews& views, const IntegrateOptions& options, TsdfVolume* volume,
                                   IntegrateReport* report) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (volume == nullptr) return InvalidArgumentError("IntegrateViews: null volume");
  if (volume->params().hash_mask + 1 != hash_slots_)
    return InvalidArgumentError(fmt::format("VolumeIntegrator was created for {} hash slots, the volume has {}",
                                            hash_slots_, volume->params().hash_mask + 1));
  for (size_t i = 0; i < views.views.size(); ++i) HOLOCAP_RETURN_IF_ERROR(CheckView(views.views[i], i));
  IntegrateReport scratch;
  IntegrateReport& r = report ? *report : scratch;
  r = IntegrateReport{};
  r.views = static_cast<int>(views.views.size());
  // Frame stamps only need to differ from the previous frame's; wrap long before INT_MAX.
  frame_ = frame_ >= (1 << 30) ? 0 : frame_ + 1;
  if (frame_ == 0) HOLOCAP_RETURN_IF_ERROR(stamps_.Fill(context_, -1));
  HOLOCAP_RETURN_IF_ERROR(frame_counters_.Fill(context_, 0));
  const auto& q = context_.queue();

  // Step A: allocation and the visible list, every view.
  const int stride = options.allocation_stride;
  for (const DeviceView& view : views.views) {
    const ViewLevel& l = view.levels[0];
    const auto wd = TransformRows(view.world_T_depth);
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(allocate_, l.depth_m.get(), l.camera_buffer.get(), wd[0], wd[1], wd[2],
                                    volume->params_buffer().get(), volume->hash_keys().get(),
                                    volume->hash_values().get(), volume->brick_coords().get(),
                                    volume->counters().get(), stamps_.get(), visible_.get(), frame_counters_.get(),
                                    static_cast<cl_int>(frame_), static_cast<cl_int>(stride)));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(q.enqueueNDRangeKernel(
        allocate_, ::cl::NullRange, ::cl::NDRange((l.width + stride - 1) / stride, (l.height + stride - 1) / stride))));
  }
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(compact_, visible_.get(), volume->hash_values().get(), volume->counters().get(),
                                  volume->params_buffer().get(), visible_slots_.get(), frame_counters_.get()));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(q.enqueueNDRangeKernel(compact_, ::cl::NullRange, ::cl::NDRange(256), ::cl::NDRange(256))));

  // The frame's one host round trip: 8 counters, to size Step B and fill the report.
  cl_int c[8];
  HOLOCAP_RETURN_IF_ERROR(frame_counters_.Read(context_, std::span<cl_int>(c, 8)));
  r.visible_bricks = c[0];
  r.dropped_bricks = c[1];
  r.allocated_bricks = c[2];
  r.probe_failures = c[3];
  r.bricks_in_use = c[5];
  r.dropped_total = c[6];
  const int live = c[4];
  if (r.dropped_bricks > 0 || r.probe_failures > 0)
    spdlog::warn(
        "TSDF pool full: {} of {} visible bricks have no pool slot ({} probe-limit failures; {} bricks in use, "
        "{} dropped since reset); integrating the allocated ones. Raise fusion.max_bricks or stream bricks out.",
        r.dropped_bricks, r.visible_bricks, r.probe_failures, r.bricks_in_use, r.dropped_total);
  if (live == 0) return OkStatus();

  // Step B: every voxel of every live visible brick, one launch per view (after the view's per-pixel
  // observation weights; the in-order queue lets one scratch image serve every view).
  const cl_int num_rows = live * (kBrickVoxels / 8);  // 8-voxel x-rows
  const size_t local = 64;  // one brick per work-group
  const size_t global = static_cast<size_t>(num_rows);
  for (const DeviceView& view : views.views) {
    const ViewLevel& l = view.levels[0];
    const size_t pixels = static_cast<size_t>(l.width) * l.height;
    if (observations_.count() < pixels) {
      HOLOCAP_ASSIGN_OR_RETURN(observations_, cl::Buffer<cl_float2>::Create(context_, pixels));
    }
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(observe_, l.depth_m.get(), l.normal.get(), l.camera_buffer.get(),
                                              1.0f / options.incidence_ref, options.distance_ref_m,
                                              observations_.get()));
    HOLOCAP_RETURN_IF_ERROR(
        HOLOCAP_CL(q.enqueueNDRangeKernel(observe_, ::cl::NullRange, ::cl::NDRange(l.width, l.height))));
    const auto dw = TransformRows(view.world_T_depth.inverse());
    const ::cl::Buffer& color = view.has_color ? view.color.get() : l.depth_m.get();  // unused without colour
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
        integrate_, visible_slots_.get(), volume->brick_coords().get(), volume->voxels().get(),
        volume->params_buffer().get(), observations_.get(), color, static_cast<cl_int>(view.has_color),
        l.camera_buffer.get(), dw[0], dw[1], dw[2], options.free_space_weight, num_rows));
    HOLOCAP_RETURN_IF_ERROR(
        HOLOCAP_CL(q.enqueueNDRangeKernel(integrate_, ::cl::NullRange, ::cl::NDRange(global), ::cl::NDRange(local))));
  }
  return OkStatus();
}

Status IntegrateViews(cl::ProgramRegistry& registry, const DeviceViews& views, const IntegrateOptions& options,
                      TsdfVolume* volume, IntegrateReport* report) {
  if (volume == nullptr) return InvalidArgumentError("IntegrateViews: null volume");
  HOLOCAP_ASSIGN_OR_RETURN(VolumeIntegrator integrator, VolumeIntegrator::Create(registry, *volume));
  return integrator.Integrate(views, options, volume, report);
}

}  // namespace holocap::fusion
