#include "fusion/detail_layer.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>

#include "capture/simulator/subject.h"
#include "core/cl/cl_status.h"
#include "core/cl/enqueue.h"
#include "core/cl/kernel_args.h"
#include "core/elapsed.h"
#include "core/option_check.h"
#include "fusion/warp_volume.h"

namespace holocap::fusion {
Status DetailLayerOptions::Validate() const {
  if (samples < 3 || samples > 64)
    return InvalidArgumentError(fmt::format("detail.samples = {}: must be in [3, 64] (algorithm.md §13: 11–15)", samples));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(spacing_m, "detail.spacing_m", 1e-4f, 0.05f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(truncation_m, "detail.truncation_m", 1e-4f, 0.1f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(max_weight, "detail.max_weight", 1.0f, 1e4f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(min_weight, "detail.min_weight", 0.0f, max_weight));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(min_incidence, "detail.min_incidence", 0.0f, 1.0f));
  if (max_rays < 1) return InvalidArgumentError(fmt::format("detail.max_rays = {}: must be >= 1", max_rays));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(normal_exponent, "detail.normal_exponent", 0.0f, 64.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(min_normal_dot, "detail.min_normal_dot", 0.0f, 1.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(visibility_m, "detail.visibility_m", 0.0f, 1.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(max_offset_m, "detail.max_offset_m", 0.0f, 0.1f));
  if (splat_px < 0 || splat_px > 4)
    return InvalidArgumentError(fmt::format("detail.splat_px = {}: must be in [0, 4]", splat_px));
  if (edge_radius_px < 0 || edge_radius_px > 8)
    return InvalidArgumentError(fmt::format("detail.edge_radius_px = {}: must be in [0, 8]", edge_radius_px));
  return CheckInRange(edge_step_m, "detail.edge_step_m", 0.0f, 1.0f);
}

Result<DetailLayer> DetailLayer::Create(cl::ProgramRegistry& registry, const DetailLayerOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  DetailLayer d;
  d.context_ = registry.context();
  d.options_ = options;
  auto get = [&](const char* name, ::cl::Kernel* k) -> Status {
    HOLOCAP_ASSIGN_OR_RETURN(*k, registry.GetKernel("detail_layer", name, {}));
    return OkStatus();
  };
  HOLOCAP_RETURN_IF_ERROR(get("detail_zbuffer", &d.zbuffer_));
  HOLOCAP_RETURN_IF_ERROR(get("detail_allocate", &d.allocate_));
  HOLOCAP_RETURN_IF_ERROR(get("detail_update", &d.update_));
  HOLOCAP_RETURN_IF_ERROR(get("detail_extract", &d.extract_));
  HOLOCAP_RETURN_IF_ERROR(get("detail_offsets", &d.offsets_));
  return d;
}

void DetailLayer::Reset() {
  for (auto& [sensor, layer] : layers_) layer.previous_rays = -1;
}

Status DetailLayer::Update(const DeviceViews& views, const TriangleMesh& mesh, const DetailMotion* motion,
                           DetailReport* report) {
  DetailReport scratch;
  DetailReport& rep = report ? *report : scratch;
  rep.rays = rep.rays_dropped = rep.resampled_rays = 0;
  const auto t0 = std::chrono::steady_clock::now();
  const DetailLayerOptions& o = options_;
  if (motion != nullptr) {
    if (motion->graph == nullptr || motion->current == nullptr || motion->previous == nullptr)
      return InvalidArgumentError("DetailLayer::Update: the motion needs a graph, a current and a previous warp");
    if (motion->pixel_nodes.size() != views.views.size() || motion->pixel_weights.size() != views.views.size())
      return InvalidArgumentError(fmt::format("DetailLayer::Update: pixel skinning for {} views, but {} views",
                                              motion->pixel_nodes.size(), views.views.size()));
    if (motion->current->num_nodes() != motion->graph->num_nodes() ||
        motion->previous->num_nodes() != motion->graph->num_nodes())
      return InvalidArgumentError("DetailLayer::Update: the warps do not match the graph's nodes");
    const std::vector<cl::Float4> cur = WarpNodeRows(*motion->graph, *motion->current);
    const std::vector<cl::Float4> prev = WarpNodeRows(*motion->graph, *motion->previous);
    if (nodes_current_.count() < cur.size()) {
      HOLOCAP_ASSIGN_OR_RETURN(nodes_current_, cl::Buffer<cl::Float4>::Create(context_, cur.size()));
      HOLOCAP_ASSIGN_OR_RETURN(nodes_previous_, cl::Buffer<cl::Float4>::Create(context_, cur.size()));
    }
    if (!cur.empty()) {
      HOLOCAP_RETURN_IF_ERROR(nodes_current_.Write(context_, std::span<const cl::Float4>(cur)));
      HOLOCAP_RETURN_IF_ERROR(nodes_previous_.Write(context_, std::span<const cl::Float4>(prev)));
    }
  }
  if (nodes_current_.count() == 0) {  // a placeholder so the kernel always has valid buffers
    HOLOCAP_ASSIGN_OR_RETURN(nodes_current_, cl::Buffer<cl::Float4>::Create(context_, 4));
    HOLOCAP_ASSIGN_OR_RETURN(nodes_previous_, cl::Buffer<cl::Float4>::Create(context_, 4));
  }
  const auto gi = TransformRows(motion ? motion->current->global.inverse() : Transform::Identity());
  const auto gp = TransformRows(motion ? motion->previous->global : Transform::Identity());

  // The coarse mesh, uploaded once for the z-buffers and for Apply.
  const size_t nv = mesh.vertices.size();
  if (mesh.normals.size() != nv)
    return InvalidArgumentError(
        fmt::format("DetailLayer::Update: the mesh has {} vertices but {} normals", nv, mesh.normals.size()));
  if (vertices_.count() < std::max<size_t>(nv, 1)) {
    HOLOCAP_ASSIGN_OR_RETURN(vertices_, cl::Buffer<cl::Float4>::Create(context_, std::max<size_t>(nv, 1)));
    HOLOCAP_ASSIGN_OR_RETURN(normals_, cl::Buffer<cl::Float4>::Create(context_, std::max<size_t>(nv, 1)));
  }
  if (nv > 0) {
    std::vector<cl::Float4> v4(nv), n4(nv);
    for (size_t i = 0; i < nv; ++i) {
      v4[i] = {mesh.vertices[i].x(), mesh.vertices[i].y(), mesh.vertices[i].z(), 1.0f};
      n4[i] = {mesh.normals[i].x(), mesh.normals[i].y(), mesh.normals[i].z(), 0.0f};
    }
    HOLOCAP_RETURN_IF_ERROR(vertices_.Write(context_, std::span<const cl::Float4>(v4)));
    HOLOCAP_RETURN_IF_ERROR(normals_.Write(context_, std::span<const cl::Float4>(n4)));
  }
  mesh_vertices_ = nv;

  if (counters_.count() < std::max<size_t>(views.views.size(), 1)) {
    HOLOCAP_ASSIGN_OR_RETURN(counters_, cl::Buffer<cl_int>::Create(context_, std::max<size_t>(views.views.size(), 1)));
  }
  HOLOCAP_RETURN_IF_ERROR(counters_.Fill(context_, 0));
  std::vector<bool> resampled;
  for (size_t vi = 0; vi < views.views.size(); ++vi) {
    const DeviceView& view = views.views[vi];
    const ViewLevel& l = view.levels[0];
    ViewLayer& layer = layers_[view.sensor_index];
    const size_t n = static_cast<size_t>(l.width) * l.height;
    if (layer.width != l.width || layer.height != l.height) {
      layer = ViewLayer{};
      layer.width = l.width;
      layer.height = l.height;
      for (int b = 0; b < 2; ++b) {
        HOLOCAP_ASSIGN_OR_RETURN(layer.ray_of_pixel[b], cl::Buffer<cl_int>::Create(context_, n));
        HOLOCAP_ASSIGN_OR_RETURN(layer.ray_depth[b], cl::Buffer<cl_float>::Create(context_, o.max_rays));
        HOLOCAP_ASSIGN_OR_RETURN(layer.ray_pixel[b], cl::Buffer<cl_int>::Create(context_, o.max_rays));
        HOLOCAP_ASSIGN_OR_RETURN(layer.samples[b],
                                 cl::Buffer<cl_float>::Create(context_, static_cast<size_t>(o.max_rays) * o.samples * 2));
      }
      HOLOCAP_ASSIGN_OR_RETURN(layer.detail_depth, cl::Buffer<cl_float>::Create(context_, n));
      HOLOCAP_ASSIGN_OR_RETURN(layer.zbuf, cl::Buffer<cl_uint>::Create(context_, n));
    }
    const auto wd = TransformRows(view.world_T_depth);
    const auto dw = TransformRows(view.world_T_depth.inverse());
    // The coarse surface in this view: d̄.
    HOLOCAP_RETURN_IF_ERROR(layer.zbuf.Fill(context_, 0xFFFFFFFFu));
    if (nv > 0) {
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(zbuffer_, vertices_.get(), normals_.get(), static_cast<cl_int>(nv),
                                                l.camera_buffer.get(), dw[0], dw[1], dw[2],
                                                static_cast<cl_int>(o.splat_px), layer.zbuf.get()));
      HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, zbuffer_, nv));
    }
    const bool have_previous = motion != nullptr && layer.previous_rays >= 0 &&
                               layer.world_T_depth.isApprox(view.world_T_depth, 1e-6);
    const int prev = layer.current, cur = 1 - layer.current;
    const cl_int slot = static_cast<cl_int>(vi);
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(allocate_, layer.zbuf.get(), static_cast<cl_int>(n),
                                              static_cast<cl_int>(o.max_rays), counters_.get(), slot,
                                              layer.ray_of_pixel[cur].get(), layer.ray_depth[cur].get(),
                                              layer.ray_pixel[cur].get()));
    HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, allocate_, n));
    resampled.push_back(have_previous);
    const cl::Buffer<cl_int4>* pixel_nodes = motion ? motion->pixel_nodes[vi] : nullptr;
    const cl::Buffer<cl::Float4>* pixel_weights = motion ? motion->pixel_weights[vi] : nullptr;
    if (motion && (pixel_nodes == nullptr || pixel_weights == nullptr || pixel_nodes->count() != n ||
                   pixel_weights->count() != n))
      return InvalidArgumentError(fmt::format("DetailLayer::Update: view {} has no level-0 pixel skinning", vi));
    // Without motion the skin buffers are not read (have_previous = 0, require_skin = 0); the
    // ray-of-pixel buffer stands in so every argument is a valid buffer.
    {
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
          update_, layer.ray_pixel[cur].get(), layer.ray_depth[cur].get(), counters_.get(), slot,
          static_cast<cl_int>(o.max_rays),
          l.camera_buffer.get(), wd[0], wd[1], wd[2], dw[0], dw[1], dw[2], l.depth_m.get(), l.normal.get(),
          static_cast<cl_int>(have_previous ? 1 : 0), layer.ray_of_pixel[prev].get(), layer.ray_depth[prev].get(),
          layer.samples[prev].get(), pixel_nodes ? pixel_nodes->get() : layer.ray_of_pixel[cur].get(),
          pixel_weights ? pixel_weights->get() : layer.ray_of_pixel[cur].get(), nodes_current_.get(),
          nodes_previous_.get(), gi[0], gi[1], gi[2], gp[0], gp[1], gp[2], static_cast<cl_int>(o.samples),
          o.spacing_m, o.truncation_m, o.max_weight, o.min_incidence, static_cast<cl_int>(motion ? 1 : 0),
          layer.samples[cur].get()));
      HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, update_, static_cast<size_t>(o.max_rays)));
    }
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(extract_, layer.ray_of_pixel[cur].get(), layer.ray_depth[cur].get(),
                                              layer.samples[cur].get(), static_cast<cl_int>(n),
                                              static_cast<cl_int>(o.samples), o.spacing_m, o.min_weight,
                                              layer.detail_depth.get()));
    HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, extract_, n));
    layer.current = cur;
    layer.previous_rays = 0;
    layer.world_T_depth = view.world_T_depth;
  }
  // One read of every view's ray count, after all views are enqueued.
  std::vector<cl_int> allocated(views.views.size(), 0);
  if (!allocated.empty()) HOLOCAP_RETURN_IF_ERROR(counters_.Read(context_, std::span<cl_int>(allocated)));
  for (size_t vi = 0; vi < allocated.size(); ++vi) {
    const int rays = std::min<int>(allocated[vi], o.max_rays);
    layers_[views.views[vi].sensor_index].previous_rays = rays;
    rep.rays += rays;
    rep.rays_dropped += allocated[vi] - rays;
    if (resampled[vi]) rep.resampled_rays += rays;
  }
  rep.update_ms = MillisecondsSince(t0);
  return OkStatus();
}

Status DetailLayer::Apply(const DeviceViews& views, TriangleMesh* mesh, DetailReport* report) {
  if (mesh == nullptr) return InvalidArgumentError("DetailLayer::Apply: null mesh");
  DetailReport scratch;
  DetailReport& rep = report ? *report : scratch;
  rep.moved_vertices = 0;
  rep.mean_offset_m = rep.max_offset_m = 0;
  const auto t0 = std::chrono::steady_clock::now();
  const size_t nv = mesh->vertices.size();
  if (nv == 0) return OkStatus();
  if (mesh->normals.size() != nv)
    return InvalidArgumentError(fmt::format("DetailLayer::Apply: the mesh has {} vertices but {} normals", nv,
                                            mesh->normals.size()));
  if (nv != mesh_vertices_)
    return InvalidArgumentError(fmt::format(
        "DetailLayer::Apply: the mesh has {} vertices but Update was given {}; pass the same mesh", nv, mesh_vertices_));
  const DetailLayerOptions& o = options_;
  HOLOCAP_ASSIGN_OR_RETURN(auto acc, cl::Buffer<cl_float2>::Create(context_, nv));
  HOLOCAP_RETURN_IF_ERROR(acc.Fill(context_, cl_float2{{0.0f, 0.0f}}));
  for (const DeviceView& view : views.views) {
    auto it = layers_.find(view.sensor_index);
    if (it == layers_.end() || it->second.previous_rays < 0) continue;
    const ViewLayer& layer = it->second;
    const auto dw = TransformRows(view.world_T_depth.inverse());
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
        offsets_, vertices_.get(), normals_.get(), static_cast<cl_int>(nv), view.levels[0].camera_buffer.get(), dw[0],
        dw[1], dw[2], layer.zbuf.get(), layer.detail_depth.get(), o.normal_exponent, o.min_normal_dot,
        o.visibility_m, o.max_offset_m, static_cast<cl_int>(o.edge_radius_px), o.edge_step_m, acc.get()));
    HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, offsets_, nv));
  }
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_float2> sums, acc.Download(context_));
  double total = 0;
  for (size_t i = 0; i < nv; ++i) {
    if (!(sums[i].s[1] > 0.0f)) continue;
    const float h = sums[i].s[0] / sums[i].s[1];
    mesh->vertices[i] += h * mesh->normals[i];
    ++rep.moved_vertices;
    total += std::abs(h);
    rep.max_offset_m = std::max(rep.max_offset_m, static_cast<double>(std::abs(h)));
  }
  rep.mean_offset_m = rep.moved_vertices > 0 ? total / rep.moved_vertices : 0.0;
  if (rep.moved_vertices > 0) capture::ComputeVertexNormals(mesh->vertices, mesh->triangles, &mesh->normals);
  rep.apply_ms = MillisecondsSince(t0);
  return OkStatus();
}

Result<DetailLayer::ViewImages> DetailLayer::Download(int sensor_index) const {
  auto it = layers_.find(sensor_index);
  if (it == layers_.end() || it->second.previous_rays < 0)
    return NotFoundError(fmt::format("DetailLayer::Download: no layer for sensor {}", sensor_index));
  const ViewLayer& layer = it->second;
  const int cur = layer.current;
  const size_t n = static_cast<size_t>(layer.width) * layer.height;
  const int S = options_.samples;
  ViewImages out;
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_uint> zbuf, layer.zbuf.Download(context_));
  out.reference_depth.resize(n);
  for (size_t i = 0; i < n; ++i) {
    float z = 0.0f;
    if (zbuf[i] != 0xFFFFFFFFu) std::memcpy(&z, &zbuf[i], sizeof z);
    out.reference_depth[i] = z;
  }
  HOLOCAP_ASSIGN_OR_RETURN(out.detail_depth, layer.detail_depth.Download(context_));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_int> ray_of_pixel, layer.ray_of_pixel[cur].Download(context_));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_float> samples, layer.samples[cur].Download(context_));
  out.samples.assign(n * S, cl::Float4{0, 0, 0, 0});
  for (size_t p = 0; p < n; ++p) {
    const int r = ray_of_pixel[p];
    if (r < 0) continue;
    for (int j = 0; j < S; ++j)
      out.samples[p * S + j] = {samples[2 * (static_cast<size_t>(r) * S + j)],
                                samples[2 * (static_cast<size_t>(r) * S + j) + 1], 0.0f, 0.0f};
  }
  return out;
}

}  // namespace holocap::fusion
