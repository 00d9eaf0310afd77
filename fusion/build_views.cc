// BuildViews: host preparation (mask, undistortion), uploads, and the launches of
// fusion/kernels/build_views.cl. See fusion/device_views.h for the contract.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "fusion/device_views.h"

namespace holocap::fusion {
namespace {

struct Kernels {
  ::cl::Kernel bilateral_filter;
  ::cl::Kernel depth_to_maps;
  ::cl::Kernel pyramid_down;
  ::cl::Kernel register_color;
  ::cl::Kernel color_to_intensity;
  ::cl::Kernel pyramid_down_intensity;
  ::cl::Kernel intensity_gradient;
};

Result<Kernels> GetKernels(cl::ProgramRegistry& registry) {
  Kernels k;
  const cl::BuildOptions options;
  HOLOCAP_ASSIGN_OR_RETURN(k.bilateral_filter, registry.GetKernel("build_views", "bilateral_filter", options));
  HOLOCAP_ASSIGN_OR_RETURN(k.depth_to_maps, registry.GetKernel("build_views", "depth_to_maps", options));
  HOLOCAP_ASSIGN_OR_RETURN(k.pyramid_down, registry.GetKernel("build_views", "pyramid_down", options));
  HOLOCAP_ASSIGN_OR_RETURN(k.register_color, registry.GetKernel("build_views", "register_color", options));
  HOLOCAP_ASSIGN_OR_RETURN(k.color_to_intensity,
                           registry.GetKernel("build_views", "color_to_intensity", options));
  HOLOCAP_ASSIGN_OR_RETURN(k.pyramid_down_intensity,
                           registry.GetKernel("build_views", "pyramid_down_intensity", options));
  HOLOCAP_ASSIGN_OR_RETURN(k.intensity_gradient,
                           registry.GetKernel("build_views", "intensity_gradient", options));
  return k;
}

bool SameCamera(const CameraModel& a, const CameraModel& b) {
  return a.width == b.width && a.height == b.height && a.fx == b.fx && a.fy == b.fy && a.cx == b.cx &&
         a.cy == b.cy && a.distortion.model == b.distortion.model && a.distortion.k == b.distortion.k;
}

bool SameParams(const cl::CameraParams& a, const cl::CameraParams& b) {
  return std::memcmp(&a, &b, sizeof(a)) == 0;
}

// The counts c with min_m ≤ c·unit_m ≤ max_m, as the inclusive range [first, last] (first > last
// when empty), so the kernel's range test is exact integer arithmetic.
std::pair<int, int> CountRange(double unit_m, double min_m, double max_m) {
  constexpr double kMaxCount = 65535.0;
  double first = std::clamp(std::ceil(min_m / unit_m), 1.0, kMaxCount + 1.0);
  while (first > 1.0 && (first - 1.0) * unit_m >= min_m) first -= 1.0;
  while (first <= kMaxCount && first * unit_m < min_m) first += 1.0;
  double last = std::clamp(std::floor(max_m / unit_m), 0.0, kMaxCount);
  while (last < kMaxCount && (last + 1.0) * unit_m <= max_m) last += 1.0;
  while (last > 0.0 && last * unit_m > max_m) last -= 1.0;
  return {static_cast<int>(first), static_cast<int>(last)};
}

// Nearest-neighbour colour remap through `map`; written by hand (a lookup per pixel) to match
// RemapDepthNearest's rounding exactly. Pixels mapping outside the source are black.
void RemapColorNearest(const ColorImage& src, const UndistortMap& map, ColorImage* out) {
  *out = ColorImage(map.map_x.width(), map.map_x.height());
  for (int y = 0; y < out->height(); ++y) {
    for (int x = 0; x < out->width(); ++x) {
      const int sx = static_cast<int>(std::lround(map.map_x.at(x, y)));
      const int sy = static_cast<int>(std::lround(map.map_y.at(x, y)));
      if (src.InBounds(sx, sy)) out->at(x, y) = src.at(sx, sy);
    }
  }
}

template <class T>
Status EnsureBuffer(const cl::Context& ctx, size_t count, cl_mem_flags flags, cl::Buffer<T>* buffer) {
  if (buffer->count() == count) return Status();
  HOLOCAP_ASSIGN_OR_RETURN(*buffer, cl::Buffer<T>::Create(ctx, count, flags));
  return Status();
}

Status WriteParams(const cl::Context& ctx, const cl::CameraParams& params, cl::CameraParams* host_copy,
                   cl::Buffer<cl::CameraParams>* buffer, bool force) {
  HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, 1, CL_MEM_READ_ONLY, buffer));
  if (!force && SameParams(params, *host_copy)) return Status();
  HOLOCAP_RETURN_IF_ERROR(buffer->Write(ctx, std::span<const cl::CameraParams>(&params, 1)));
  *host_copy = params;
  return Status();
}

// What the launch phase needs to know about one view, decided on the host.
struct Launch {
  int min_count = 1;
  int max_count = 0;
  float max_delta_counts = 0;
  std::array<cl_float4, 3> color_T_depth_rows{};
};

// Host preparation and uploads of one frame into `view`. Enqueues no kernel.
Status PrepareView(const cl::Context& ctx, const capture::Frame& frame, const calib::Rig& rig,
                   const BuildViewsOptions& options, DeviceView* view, Launch* launch) {
  if (frame.sensor_index < 0 || frame.sensor_index >= static_cast<int>(rig.sensors.size()))
    return InvalidArgumentError(fmt::format("BuildViews: frame sensor_index {} is outside the rig ({} sensors)",
                                            frame.sensor_index, rig.sensors.size()));
  const calib::Sensor& sensor = rig.sensors[frame.sensor_index];
  HOLOCAP_RETURN_IF_ERROR(sensor.depth.Validate().WithContext(fmt::format("sensor '{}' depth camera", sensor.id)));
  const DepthImage& depth = frame.depth;
  if (depth.width() != sensor.depth.width || depth.height() != sensor.depth.height)
    return InvalidArgumentError(fmt::format(
        "BuildViews: sensor '{}' depth image is {}x{} but rig.yaml says {}x{}; check the sequence's rig.yaml",
        sensor.id, depth.width(), depth.height(), sensor.depth.width, sensor.depth.height));
  if (!std::isfinite(depth.unit_m) || !(depth.unit_m > 0))
    return InvalidArgumentError(
        fmt::format("BuildViews: sensor '{}' depth unit_m = {} must be positive", sensor.id, depth.unit_m));

  // Mask first (it lives on the captured, distorted pixel grid), then undistort.
  const DepthImage* upload = &depth;
  ViewStaging& staging = view->staging;
  if (options.use_masks && !frame.mask.empty()) {
    if (frame.mask.width() != depth.width() || frame.mask.height() != depth.height())
      return InvalidArgumentError(fmt::format("BuildViews: sensor '{}' mask is {}x{} but its depth is {}x{}",
                                              sensor.id, frame.mask.width(), frame.mask.height(),
                                              depth.width(), depth.height()));
    staging.host_depth = depth;
    std::vector<uint16_t>& counts = staging.host_depth.counts.pixels();
    const std::vector<uint8_t>& mask = frame.mask.pixels();
    for (size_t i = 0; i < counts.size(); ++i)
      if (mask[i] == 0) counts[i] = 0;
    upload = &staging.host_depth;
  }
  const bool silhouette = options.use_masks && !frame.mask.empty();
  if (silhouette) {
    staging.host_silhouette = Mask(frame.mask.width(), frame.mask.height());
    const std::vector<uint8_t>& mask = frame.mask.pixels();
    std::vector<uint8_t>& out = staging.host_silhouette.pixels();
    for (size_t i = 0; i < mask.size(); ++i) out[i] = mask[i] != 0 ? 1 : 0;
  }
  if (!sensor.depth.distortion.IsNone()) {
    if (!SameCamera(staging.depth_map_camera, sensor.depth)) {
      staging.depth_map = sensor.depth.BuildUndistortMap();
      staging.depth_map_camera = sensor.depth;
    }
    staging.host_depth = RemapDepthNearest(*upload, staging.depth_map);
    upload = &staging.host_depth;
    if (silhouette) staging.host_silhouette = RemapMaskNearest(staging.host_silhouette, staging.depth_map);
  }

  const size_t n = depth.counts.size();
  const bool resized = view->levels[0].width != depth.width() || view->levels[0].height != depth.height();
  HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, n, CL_MEM_READ_ONLY, &staging.counts));
  HOLOCAP_RETURN_IF_ERROR(staging.counts.Write(ctx, upload->counts.pixels()));
  HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, n, CL_MEM_READ_WRITE, &view->color));
  view->has_silhouette = silhouette;
  if (silhouette) {
    HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, n, CL_MEM_READ_ONLY, &view->silhouette));
    HOLOCAP_RETURN_IF_ERROR(view->silhouette.Write(ctx, staging.host_silhouette.pixels()));
  }

  cl::CameraParams params = cl::MakeCameraParams(sensor.depth.WithoutDistortion(), depth.unit_m,
                                                 sensor.min_depth_m, sensor.max_depth_m);
  for (int l = 0; l < kPyramidLevels; ++l) {
    ViewLevel& level = view->levels[l];
    if (l > 0) params = cl::HalveCamera(view->levels[l - 1].camera);
    if (params.width < 1 || params.height < 1)
      return InvalidArgumentError(fmt::format("BuildViews: sensor '{}' depth {}x{} is too small for {} pyramid levels",
                                              sensor.id, depth.width(), depth.height(), kPyramidLevels));
    const size_t nl = static_cast<size_t>(params.width) * params.height;
    HOLOCAP_RETURN_IF_ERROR(WriteParams(ctx, params, &level.camera, &level.camera_buffer, resized));
    level.width = params.width;
    level.height = params.height;
    HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, nl, CL_MEM_READ_WRITE, &level.depth_m));
    HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, nl, CL_MEM_READ_WRITE, &level.vertex));
    HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, nl, CL_MEM_READ_WRITE, &level.normal));
    HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, nl, CL_MEM_READ_WRITE, &level.intensity));
    HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, 2 * nl, CL_MEM_READ_WRITE, &level.gradient));
  }

  view->sensor_index = frame.sensor_index;
  view->world_T_depth = sensor.world_T_depth;
  view->has_color = !frame.color.empty();
  if (view->has_color) {
    const ColorImage& color = frame.color;
    if (color.width() != sensor.color.width || color.height() != sensor.color.height)
      return InvalidArgumentError(fmt::format(
          "BuildViews: sensor '{}' colour image is {}x{} but rig.yaml says {}x{}; check the sequence's rig.yaml",
          sensor.id, color.width(), color.height(), sensor.color.width, sensor.color.height));
    HOLOCAP_RETURN_IF_ERROR(sensor.color.Validate().WithContext(fmt::format("sensor '{}' colour camera", sensor.id)));
    const ColorImage* rgb = &color;
    if (!sensor.color.distortion.IsNone()) {
      if (!SameCamera(staging.color_map_camera, sensor.color)) {
        staging.color_map = sensor.color.BuildUndistortMap();
        staging.color_map_camera = sensor.color;
      }
      RemapColorNearest(color, staging.color_map, &staging.host_color);
      rgb = &staging.host_color;
    }
    const size_t bytes = 3 * rgb->size();
    HOLOCAP_RETURN_IF_ERROR(EnsureBuffer(ctx, bytes, CL_MEM_READ_ONLY, &staging.rgb));
    static_assert(sizeof(Rgb8) == 3);
    HOLOCAP_RETURN_IF_ERROR(staging.rgb.Write(
        ctx, std::span<const cl_uchar>(reinterpret_cast<const cl_uchar*>(rgb->data()), bytes)));
    const cl::CameraParams color_params = cl::MakeCameraParams(sensor.color.WithoutDistortion(), 1.0);
    HOLOCAP_RETURN_IF_ERROR(
        WriteParams(ctx, color_params, &staging.color_params, &staging.color_camera, /*force=*/false));
    const Eigen::Matrix<double, 3, 4> m = sensor.color_T_depth.matrix().topRows<3>();
    for (int r = 0; r < 3; ++r)
      launch->color_T_depth_rows[r] = {{static_cast<cl_float>(m(r, 0)), static_cast<cl_float>(m(r, 1)),
                                        static_cast<cl_float>(m(r, 2)), static_cast<cl_float>(m(r, 3))}};
  }

  const auto [first, last] = CountRange(depth.unit_m, sensor.min_depth_m, sensor.max_depth_m);
  launch->min_count = first;
  launch->max_count = last;
  launch->max_delta_counts = static_cast<float>(options.bilateral_max_delta_m / depth.unit_m);
  return Status();
}

template <class... Args>
Status Run(const cl::Context& ctx, ::cl::Kernel& kernel, int width, int height, const Args&... args) {
  cl_uint index = 0;
  Status status;
  auto set = [&](const auto& arg) {
    if (!status.ok()) return;
    status = HOLOCAP_CL(kernel.setArg(index++, arg));
  };
  (set(args), ...);
  HOLOCAP_RETURN_IF_ERROR(status);
  return HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(kernel, ::cl::NullRange, ::cl::NDRange(width, height)));
}

// Enqueues every kernel of one prepared view; no host wait.
Status EnqueueView(const cl::Context& ctx, Kernels& k, const BuildViewsOptions& options, const Launch& launch,
                   DeviceView& view) {
  const ViewLevel& l0 = view.levels[0];
  const int radius = options.bilateral ? options.bilateral_radius_px : 0;
  const cl_float inv_sigma_range_sq = 1.0f / (options.bilateral_sigma_range_m * options.bilateral_sigma_range_m);
  const cl_float inv_sigma_space_sq = 1.0f / (options.bilateral_sigma_space_px * options.bilateral_sigma_space_px);
  HOLOCAP_RETURN_IF_ERROR(Run(ctx, k.bilateral_filter, l0.width, l0.height, view.staging.counts.get(),
                              l0.camera_buffer.get(), cl_int{launch.min_count}, cl_int{launch.max_count},
                              cl_float{launch.max_delta_counts}, cl_int{radius}, inv_sigma_range_sq,
                              inv_sigma_space_sq, l0.depth_m.get())
                              .WithContext("bilateral_filter"));
  for (int l = 0; l < kPyramidLevels; ++l) {
    const ViewLevel& level = view.levels[l];
    if (l > 0) {
      const ViewLevel& fine = view.levels[l - 1];
      HOLOCAP_RETURN_IF_ERROR(Run(ctx, k.pyramid_down, level.width, level.height, fine.depth_m.get(),
                                  fine.camera_buffer.get(), level.camera_buffer.get(),
                                  cl_float{options.pyramid_max_delta_m}, level.depth_m.get())
                                  .WithContext("pyramid_down"));
    }
    HOLOCAP_RETURN_IF_ERROR(Run(ctx, k.depth_to_maps, level.width, level.height, level.depth_m.get(),
                                level.camera_buffer.get(), cl_float{options.normal_central_max_delta_m},
                                cl_float{options.normal_one_sided_max_delta_m}, level.vertex.get(),
                                level.normal.get())
                                .WithContext("depth_to_maps"));
  }
  if (view.has_color) {
    HOLOCAP_RETURN_IF_ERROR(Run(ctx, k.register_color, l0.width, l0.height, l0.depth_m.get(),
                                l0.camera_buffer.get(), view.staging.rgb.get(), view.staging.color_camera.get(),
                                launch.color_T_depth_rows[0], launch.color_T_depth_rows[1],
                                launch.color_T_depth_rows[2], view.color.get())
                                .WithContext("register_color"));
  } else {
    HOLOCAP_RETURN_IF_ERROR(view.color.Fill(ctx, 0u));
  }
  HOLOCAP_RETURN_IF_ERROR(Run(ctx, k.color_to_intensity, l0.width, l0.height, view.color.get(), cl_int{l0.width},
                              cl_int{l0.height}, l0.intensity.get())
                              .WithContext("color_to_intensity"));
  for (int l = 0; l < kPyramidLevels; ++l) {
    const ViewLevel& level = view.levels[l];
    if (l > 0) {
      const ViewLevel& fine = view.levels[l - 1];
      HOLOCAP_RETURN_IF_ERROR(Run(ctx, k.pyramid_down_intensity, level.width, level.height, fine.intensity.get(),
                                  fine.camera_buffer.get(), level.depth_m.get(), level.camera_buffer.get(),
                                  level.intensity.get())
                                  .WithContext("pyramid_down_intensity"));
    }
    HOLOCAP_RETURN_IF_ERROR(Run(ctx, k.intensity_gradient, level.width, level.height, level.intensity.get(),
                                cl_int{level.width}, cl_int{level.height}, level.gradient.get())
                                .WithContext("intensity_gradient"));
  }
  return Status();
}

}  // namespace

Status BuildViews(cl::ProgramRegistry& registry, const capture::FrameSet& frame_set, const calib::Rig& rig,
                  const BuildViewsOptions& options, DeviceViews* views) {
  if (views == nullptr) return InvalidArgumentError("BuildViews: `views` is null");
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  const cl::Context& ctx = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(Kernels kernels, GetKernels(registry));
  views->views.resize(frame_set.frames.size());
  std::vector<Launch> launches(frame_set.frames.size());
  // All uploads first: a blocking write on the in-order queue would otherwise wait for the
  // kernels of the views before it.
  for (size_t i = 0; i < frame_set.frames.size(); ++i)
    HOLOCAP_RETURN_IF_ERROR(PrepareView(ctx, frame_set.frames[i], rig, options, &views->views[i], &launches[i]));
  for (size_t i = 0; i < frame_set.frames.size(); ++i)
    HOLOCAP_RETURN_IF_ERROR(EnqueueView(ctx, kernels, options, launches[i], views->views[i])
                                .WithContext(fmt::format("BuildViews: view {}", i)));
  return Status();
}

}  // namespace holocap::fusion
