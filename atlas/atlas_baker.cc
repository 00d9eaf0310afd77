// AtlasBaker: launcher of atlas/kernels/bake_atlas.cl. See atlas_baker.h.
#include "atlas/atlas_baker.h"

#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstring>

#include "atlas/atlas_kernels.h"
#include "core/cl/camera_params.h"
#include "core/cl/enqueue.h"
#include "core/cl/kernel_args.h"

namespace holocap::atlas {
namespace {

constexpr int kMaxViews = 32;
constexpr size_t kSquaresPerGroup = 64;

// Host twin of AtlasView in kernels/bake_atlas.cl.
struct AtlasView {
  cl_float4 color_rows[3];
  cl_float4 depth_rows[3];
  cl_float4 color_center;
  cl::CameraParams color_cam;
  cl::CameraParams depth_cam;
  cl_int color_offset;
  cl_int depth_offset;
  cl_int pad0, pad1;
};
static_assert(sizeof(AtlasView) == 224, "must match AtlasView in bake_atlas.cl");
static_assert(offsetof(AtlasView, color_cam) == 112 && offsetof(AtlasView, color_offset) == 208,
              "must match AtlasView in bake_atlas.cl");

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

template <class T>
Status Ensure(const cl::Context& ctx, size_t n, cl::Buffer<T>* b, cl_mem_flags flags = CL_MEM_READ_WRITE) {
  if (b->count() >= n && b->count() > 0) return OkStatus();
  HOLOCAP_ASSIGN_OR_RETURN(*b, cl::Buffer<T>::Create(ctx, std::max<size_t>(n, 1), flags));
  return OkStatus();
}

}  // namespace

Status AtlasOptions::Validate() const {
  HOLOCAP_RETURN_IF_ERROR(layout.Validate());
  if (!std::isfinite(normal_exponent) || !(normal_exponent > 0.0f) || normal_exponent > 64.0f)
    return InvalidArgumentError(fmt::format("atlas.normal_exponent = {}: must be in (0, 64] (4 is the default)",
                                            normal_exponent));
  if (!std::isfinite(min_normal_dot) || min_normal_dot < 0.0f || min_normal_dot >= 1.0f)
    return InvalidArgumentError(fmt::format("atlas.min_normal_dot = {}: must be in [0, 1)", min_normal_dot));
  if (!std::isfinite(visibility_tolerance_m) || !(visibility_tolerance_m > 0.0f) || visibility_tolerance_m > 0.5f)
    return InvalidArgumentError(fmt::format(
        "atlas.visibility_tolerance_m = {}: must be in (0, 0.5] metres (0.015 is the default)", visibility_tolerance_m));
  if (discontinuity_radius_px < 0 || discontinuity_radius_px > 32)
    return InvalidArgumentError(fmt::format("atlas.discontinuity_radius_px = {}: must be in [0, 32]",
                                            discontinuity_radius_px));
  if (discontinuity_step_px < 1 || discontinuity_step_px > 16)
    return InvalidArgumentError(fmt::format("atlas.discontinuity_step_px = {}: must be in [1, 16]",
                                            discontinuity_step_px));
  if (!std::isfinite(discontinuity_tolerance_m) || !(discontinuity_tolerance_m > 0.0f))
    return InvalidArgumentError(fmt::format("atlas.discontinuity_tolerance_m = {}: must be a positive distance in metres",
                                            discontinuity_tolerance_m));
  if (!std::isfinite(min_relative_weight) || min_relative_weight < 0.0f || min_relative_weight > 1.0f)
    return InvalidArgumentError(fmt::format("atlas.min_relative_weight = {}: must be in [0, 1] (0 keeps every view)",
                                            min_relative_weight));
  if (!std::isfinite(min_weight) || min_weight < 0.0f)
    return InvalidArgumentError(fmt::format("atlas.min_weight = {}: must be >= 0", min_weight));
  return OkStatus();
}

Result<AtlasBaker> AtlasBaker::Create(cl::ProgramRegistry& registry, const AtlasOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  AtlasBaker b;
  b.context_ = registry.context();
  b.options_ = options;
  HOLOCAP_ASSIGN_OR_RETURN(b.weights_, registry.GetKernel("bake_atlas", "vertex_view_weights", {}));
  HOLOCAP_ASSIGN_OR_RETURN(b.texels_, registry.GetKernel("bake_atlas", "bake_squares", {}));
  HOLOCAP_ASSIGN_OR_RETURN(b.pack_, registry.GetKernel("bake_atlas", "pack_rgba", {}));
  return b;
}

Status AtlasBaker::Bake(const fusion::DeviceViews& views, const calib::Rig& rig, TriangleMesh* mesh,
                        AtlasTimings* timings) {
  if (mesh == nullptr) return InvalidArgumentError("AtlasBaker::Bake: `mesh` is null");
  const size_t nv = mesh->vertices.size(), nf = mesh->triangles.size();
  if (nf == 0) return InvalidArgumentError("AtlasBaker::Bake: the mesh has no triangles");
  if (mesh->normals.size() != nv)
    return InvalidArgumentError(fmt::format("AtlasBaker::Bake: the mesh has {} normals for {} vertices; the atlas "
                                            "weights need one unit normal per vertex",
                                            mesh->normals.size(), nv));
  if (views.views.size() > static_cast<size_t>(kMaxViews))
    return InvalidArgumentError(fmt::format("AtlasBaker::Bake: {} views; at most {} are supported", views.views.size(),
                                            kMaxViews));
  HOLOCAP_ASSIGN_OR_RETURN(AtlasLayout layout, AtlasLayout::For(static_cast<int64_t>(nf), options_.layout));
  const auto t0 = Clock::now();

  // Mesh upload.
  std::vector<cl_float4> v4(nv), n4(nv);
  for (size_t i = 0; i < nv; ++i) {
    const Eigen::Vector3f& p = mesh->vertices[i];
    const Eigen::Vector3f& n = mesh->normals[i];
    v4[i] = {{p.x(), p.y(), p.z(), 1.0f}};
    n4[i] = {{n.x(), n.y(), n.z(), 0.0f}};
  }
  std::vector<cl_int> tri(3 * nf);
  for (size_t f = 0; f < nf; ++f) {
    for (int c = 0; c < 3; ++c) {
      const int k = mesh->triangles[f][c];
      if (k < 0 || static_cast<size_t>(k) >= nv)
        return InvalidArgumentError(fmt::format("AtlasBaker::Bake: triangle {} has vertex index {} outside [0, {})", f,
                                                k, nv));
      tri[3 * f + c] = k;
    }
  }
  std::vector<cl_uint> col(nv, 0u);
  if (mesh->colors.size() == nv)
    for (size_t i = 0; i < nv; ++i)
      col[i] = mesh->colors[i].r | (mesh->colors[i].g << 8) | (mesh->colors[i].b << 16) | (255u << 24);

  // Views: parameters and the packed depth / colour.
  std::vector<AtlasView> av(views.views.size());
  size_t depth_floats = 0, rgba_pixels = 0;
  for (size_t v = 0; v < views.views.size(); ++v) {
    const fusion::DeviceView& dv = views.views[v];
    if (dv.sensor_index < 0 || static_cast<size_t>(dv.sensor_index) >= rig.sensors.size())
      return InvalidArgumentError(fmt::format("AtlasBaker::Bake: view {} has sensor index {}, the rig has {} sensors", v,
                                              dv.sensor_index, rig.sensors.size()));
    const calib::Sensor& sensor = rig.sensors[dv.sensor_index];
    AtlasView& a = av[v];
    std::memset(&a, 0, sizeof(a));
    const Transform world_T_color = dv.world_T_depth * sensor.color_T_depth.inverse();
    const std::array<cl_float4, 3> cr = fusion::TransformRows(world_T_color.inverse());
    const std::array<cl_float4, 3> dr = fusion::TransformRows(dv.world_T_depth.inverse());
    for (int r = 0; r < 3; ++r) {
      a.color_rows[r] = cr[r];
      a.depth_rows[r] = dr[r];
    }
    const Eigen::Vector3d c = world_T_color.translation();
    a.color_center = {{static_cast<float>(c.x()), static_cast<float>(c.y()), static_cast<float>(c.z()), 1.0f}};
    a.depth_cam = dv.levels[0].camera;
    a.depth_offset = static_cast<cl_int>(depth_floats);
    depth_floats += static_cast<size_t>(a.depth_cam.width) * a.depth_cam.height;
    if (dv.has_color && dv.staging.rgb.count() > 0) {
      a.color_cam = dv.staging.color_params;
      a.color_offset = static_cast<cl_int>(rgba_pixels);
      rgba_pixels += static_cast<size_t>(a.color_cam.width) * a.color_cam.height;
    } else {
      a.color_offset = -1;
    }
  }
  const int num_views = static_cast<int>(av.size());
  const size_t atlas_bytes = 3 * static_cast<size_t>(layout.width) * layout.height;
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, nv, &vertices_));
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, nv, &normals_));
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, 3 * nf, &triangles_));
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, nv, &colors_));
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, nv * std::max(num_views, 1), &weights_buffer_));
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, depth_floats, &depth_));
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, rgba_pixels, &rgba_));
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, atlas_bytes, &atlas_));
  HOLOCAP_RETURN_IF_ERROR(Ensure(context_, sizeof(AtlasView) * std::max(num_views, 1), &views_buffer_));
  HOLOCAP_RETURN_IF_ERROR(vertices_.Write(context_, v4));
  HOLOCAP_RETURN_IF_ERROR(normals_.Write(context_, n4));
  HOLOCAP_RETURN_IF_ERROR(triangles_.Write(context_, tri));
  HOLOCAP_RETURN_IF_ERROR(colors_.Write(context_, col));
  if (num_views > 0)
    HOLOCAP_RETURN_IF_ERROR(views_buffer_.Write(
        context_, std::span<const cl_uchar>(reinterpret_cast<const cl_uchar*>(av.data()), sizeof(AtlasView) * av.size())));
  const ::cl::CommandQueue& q = context_.queue();
  for (size_t v = 0; v < av.size(); ++v) {
    const fusion::DeviceView& dv = views.views[v];
    const size_t dbytes = sizeof(cl_float) * static_cast<size_t>(av[v].depth_cam.width) * av[v].depth_cam.height;
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(
        q.enqueueCopyBuffer(dv.levels[0].depth_m.get(), depth_.get(), 0, sizeof(cl_float) * av[v].depth_offset, dbytes)));
    if (av[v].color_offset >= 0) {  // RGB bytes → RGBA words
      const cl_int pixels = av[v].color_cam.width * av[v].color_cam.height;
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(pack_, dv.staging.rgb.get(), pixels, rgba_.get(), av[v].color_offset));
      HOLOCAP_RETURN_IF_ERROR(
          HOLOCAP_CL(q.enqueueNDRangeKernel(pack_, ::cl::NullRange, ::cl::NDRange(static_cast<size_t>(pixels)))));
    }
  }
  const auto t1 = Clock::now();

  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
      weights_, vertices_.get(), normals_.get(), static_cast<cl_int>(nv), views_buffer_.get(), static_cast<cl_int>(num_views),
      depth_.get(), options_.min_normal_dot, options_.normal_exponent, static_cast<cl_int>(options_.discontinuity_radius_px),
      static_cast<cl_int>(options_.discontinuity_step_px), options_.discontinuity_tolerance_m, weights_buffer_.get()));
  HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, weights_, nv));
  const int64_t num_squares = static_cast<int64_t>(layout.rows_used()) * layout.squares_per_row;
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
      texels_, vertices_.get(), triangles_.get(), colors_.get(), static_cast<cl_int>(nf), weights_buffer_.get(),
      views_buffer_.get(), static_cast<cl_int>(num_views), depth_.get(), rgba_.get(), static_cast<cl_int>(layout.square),
      static_cast<cl_int>(layout.squares_per_row), static_cast<cl_int>(layout.width), options_.visibility_tolerance_m,
      options_.min_weight, options_.min_relative_weight, static_cast<cl_int>(num_squares), atlas_.get()));
  // Work-groups of 64 squares: PoCL's own choice ran the 50k-triangle bake in 100 ms instead of
  // 80 (atlas_benchmark, quiet machine) [measured].
  const size_t global = (static_cast<size_t>(num_squares) + kSquaresPerGroup - 1) / kSquaresPerGroup * kSquaresPerGroup;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(
      q.enqueueNDRangeKernel(texels_, ::cl::NullRange, ::cl::NDRange(global), ::cl::NDRange(kSquaresPerGroup))));
  // Rows below the used squares, and the columns right of the last full square, are black.
  const size_t used_bytes = 3 * static_cast<size_t>(layout.rows_used()) * layout.square * layout.width;
  const cl_uchar zero = 0;
  if (used_bytes < atlas_bytes)
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(q.enqueueFillBuffer(atlas_.get(), zero, used_bytes, atlas_bytes - used_bytes)));

  mesh->texture = ColorImage(layout.width, layout.height);
  HOLOCAP_RETURN_IF_ERROR(atlas_.Read(
      context_, std::span<cl_uchar>(reinterpret_cast<cl_uchar*>(mesh->texture.data()), atlas_bytes)));
  if (layout.squares_per_row * layout.square < layout.width) {
    for (int y = 0; y < layout.height; ++y)
      for (int x = layout.squares_per_row * layout.square; x < layout.width; ++x) mesh->texture.at(x, y) = Rgb8{};
  }
  const auto t3 = Clock::now();
  layout.CornerUvs(&mesh->corner_uvs);
  if (timings != nullptr) {
    timings->upload_ms = Ms(t0, t1);
    timings->bake_ms = Ms(t1, t3);
  }
  return OkStatus();
}

}  // namespace holocap::atlas
