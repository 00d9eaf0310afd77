// AtlasBaker: launcher of atlas/kernels/bake_atlas.cl. See atlas_baker.h.
#include "atlas/atlas_baker.h"

#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstring>

#include "atlas/atlas_kernels.h"
#include "atlas/atlas_views.h"
#include "core/cl/camera_params.h"
#include "core/cl/enqueue.h"
#include "core/cl/kernel_args.h"

namespace holocap::atlas {
namespace {

constexpr size_t kSquaresPerGroup = 64;

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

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
  HOLOCAP_ASSIGN_OR_RETURN(b.packed_, PackedAtlasViews::Create(registry));
  return b;
}

Status AtlasBaker::Bake(const fusion::DeviceViews& views, const calib::Rig& rig, TriangleMesh* mesh,
                        AtlasTimings* timings) {
  if (mesh == nullptr) return InvalidArgumentError("AtlasBaker::Bake: `mesh` is null");
  if (mesh->triangles.empty()) return InvalidArgumentError("AtlasBaker::Bake: the mesh has no triangles");
  const auto t0 = Clock::now();
  HOLOCAP_RETURN_IF_ERROR(packed_.Pack(views, rig, "AtlasBaker::Bake"));
  const auto t1 = Clock::now();
  HOLOCAP_RETURN_IF_ERROR(Bake(packed_, mesh, timings));
  if (timings != nullptr) timings->upload_ms += Ms(t0, t1);
  return OkStatus();
}

Status AtlasBaker::Bake(const PackedAtlasViews& packed, TriangleMesh* mesh, AtlasTimings* timings) {
  if (mesh == nullptr) return InvalidArgumentError("AtlasBaker::Bake: `mesh` is null");
  const size_t nv = mesh->vertices.size(), nf = mesh->triangles.size();
  if (nf == 0) return InvalidArgumentError("AtlasBaker::Bake: the mesh has no triangles");
  HOLOCAP_ASSIGN_OR_RETURN(AtlasLayout layout, AtlasLayout::For(static_cast<int64_t>(nf), options_.layout));
  const auto t0 = Clock::now();

  // Mesh upload.
  std::vector<cl_float4> v4, n4;
  HOLOCAP_RETURN_IF_ERROR(
      PackMeshVertices(*mesh, "AtlasBaker::Bake", "the atlas weights need one unit normal per vertex", &v4, &n4));
  std::vector<cl_int> tri(3 * nf);
  for (size_t f = 0; f < nf; ++f) {
    for (int c = 0; c < 3; ++c) {
      tri[3 * f + c] = mesh->triangles[f][c];  // checked by PackMeshVertices
    }
  }
  std::vector<cl_uint> col(nv, 0u);
  if (mesh->colors.size() == nv)
    for (size_t i = 0; i < nv; ++i)
      col[i] = mesh->colors[i].r | (mesh->colors[i].g << 8) | (mesh->colors[i].b << 16) | (255u << 24);

  const int num_views = packed.num_views();
  const size_t atlas_bytes = 3 * static_cast<size_t>(layout.width) * layout.height;
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv, &vertices_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv, &normals_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, 3 * nf, &triangles_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv, &colors_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv * std::max(num_views, 1), &weights_buffer_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, atlas_bytes, &atlas_));
  HOLOCAP_RETURN_IF_ERROR(vertices_.Write(context_, v4));
  HOLOCAP_RETURN_IF_ERROR(normals_.Write(context_, n4));
  HOLOCAP_RETURN_IF_ERROR(triangles_.Write(context_, tri));
  HOLOCAP_RETURN_IF_ERROR(colors_.Write(context_, col));
  const ::cl::CommandQueue& q = context_.queue();
  const auto t1 = Clock::now();

  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
      weights_, vertices_.get(), normals_.get(), static_cast<cl_int>(nv), packed.views().get(), static_cast<cl_int>(num_views),
      packed.depth().get(), options_.min_normal_dot, options_.normal_exponent, static_cast<cl_int>(options_.discontinuity_radius_px),
      static_cast<cl_int>(options_.discontinuity_step_px), options_.discontinuity_tolerance_m, weights_buffer_.get()));
  HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, weights_, nv));
  const int64_t num_squares = static_cast<int64_t>(layout.rows_used()) * layout.squares_per_row;
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
      texels_, vertices_.get(), triangles_.get(), colors_.get(), static_cast<cl_int>(nf), weights_buffer_.get(),
      packed.views().get(), static_cast<cl_int>(num_views), packed.depth().get(), packed.rgba().get(),
      static_cast<cl_int>(layout.square),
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
