#include "fusion/warp_volume.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <unordered_map>

#include "core/cl/cl_status.h"
#include "core/cl/enqueue.h"
#include "core/cl/kernel_args.h"
#include "core/elapsed.h"
#include "core/option_check.h"

namespace holocap::fusion {
namespace {

constexpr size_t kWarpCandidates = 2;  // WARP_CANDIDATES in warp_volume.cl

}  // namespace

Status WarpFusionOptions::Validate() const {
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(same_surface_min, "WarpFusionOptions.same_surface_min", 0.0f, 1.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(association_m, "WarpFusionOptions.association_m", 0.0f, 1.0f));
  if (splat_px < 0 || splat_px > 4)
    return InvalidArgumentError(fmt::format("WarpFusionOptions.splat_px = {}: must be in [0, 4]", splat_px));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(free_space_weight, "WarpFusionOptions.free_space_weight", 0.0f, 1e3f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(distance_ref_m, "WarpFusionOptions.distance_ref_m", 1e-3f, 100.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(replace_residual, "WarpFusionOptions.replace_residual", 0.0f, 1.01f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(residual_normal_min, "WarpFusionOptions.residual_normal_min", -1.0f, 1.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(residual_mu_m, "WarpFusionOptions.residual_mu_m", 1e-4f, 1.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(skin_extra_radius_m, "WarpFusionOptions.skin_extra_radius_m", 0.0f, 1.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(edge_min, "WarpFusionOptions.edge_min", 0.0f, 1.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(edge_max, "WarpFusionOptions.edge_max", 1.0f, 100.0f));
  HOLOCAP_RETURN_IF_ERROR(CheckInRange(warped_weight_scale, "WarpFusionOptions.warped_weight_scale", 0.0f, 1e3f));
  return OkStatus();
}

std::vector<cl::Float4> WarpNodeRows(const DeformationGraph& graph, const WarpField& warp) {
  std::vector<cl::Float4> rows(static_cast<size_t>(graph.num_nodes()) * 4);
  for (int k = 0; k < graph.num_nodes(); ++k) {
    const Eigen::Matrix3f& r = warp.node_rotations[k];
    const Eigen::Vector3f& g = graph.node_positions[k];
    const Eigen::Vector3f& t = warp.node_translations[k];
    for (int i = 0; i < 3; ++i) rows[4 * k + i] = cl::Float4{r(i, 0), r(i, 1), r(i, 2), g[i]};
    rows[4 * k + 3] = cl::Float4{t.x(), t.y(), t.z(), 0.0f};
  }
  return rows;
}

BrickCandidates ComputeBrickCandidates(const DeformationGraph& graph, std::span<const Eigen::Vector3i> coords,
                                       float voxel_m, float extra_radius_m) {
  BrickCandidates out;
  out.offsets.reserve(coords.size() + 1);
  out.offsets.push_back(0);
  const float brick_m = voxel_m * kBrickSize;
  // The voxel centres of a brick lie within (7/2)·√3 voxels of its centre.
  const float reach = 3.0f * graph.skin_sigma_m + extra_radius_m + 0.5f * (kBrickSize - 1) * voxel_m * std::sqrt(3.0f);
  const float reach2 = reach * reach;
  // Nodes binned on a grid of the brick size, so each brick scans only the cells in reach.
  const int r_cells = static_cast<int>(std::ceil(reach / brick_m));
  std::unordered_map<int64_t, std::vector<int32_t>> cells;
  auto cell_of = [&](const Eigen::Vector3f& p) {
    return Eigen::Vector3i(static_cast<int>(std::floor(p.x() / brick_m)), static_cast<int>(std::floor(p.y() / brick_m)),
                           static_cast<int>(std::floor(p.z() / brick_m)));
  };
  for (int k = 0; k < graph.num_nodes(); ++k) cells[BrickKey(cell_of(graph.node_positions[k]))].push_back(k);
  std::vector<int32_t> found;
  for (const Eigen::Vector3i& b : coords) {
    const Eigen::Vector3f centre = (b.cast<float>() + Eigen::Vector3f::Constant(0.5f)) * brick_m;
    found.clear();
    for (int dz = -r_cells; dz <= r_cells; ++dz)
      for (int dy = -r_cells; dy <= r_cells; ++dy)
        for (int dx = -r_cells; dx <= r_cells; ++dx) {
          auto it = cells.find(BrickKey(b + Eigen::Vector3i(dx, dy, dz)));
          if (it == cells.end()) continue;
          for (int32_t k : it->second)
            if ((graph.node_positions[k] - centre).squaredNorm() <= reach2) found.push_back(k);
        }
    std::sort(found.begin(), found.end());
    out.nodes.insert(out.nodes.end(), found.begin(), found.end());
    out.offsets.push_back(static_cast<int32_t>(out.nodes.size()));
  }
  return out;
}

Result<WarpFusion> WarpFusion::Create(cl::ProgramRegistry& registry, const TsdfVolume& key, const TsdfVolume& data,
                                      const WarpFusionOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (key.options().voxel_m != data.options().voxel_m)
    return InvalidArgumentError(fmt::format("WarpFusion: key voxels are {} m but data voxels {} m; use one size",
                                            key.options().voxel_m, data.options().voxel_m));
  WarpFusion w;
  w.context_ = registry.context();
  w.options_ = options;
  const cl::DeviceInfo& info = w.context_.info();
  if (!info.int64_atomics || !info.int64_extended_atomics)
    return UnavailableError(fmt::format(
        "OpenCL device '{}' lacks {}: the non-rigid volume warp needs 64-bit compare-and-swap and atom_min; choose "
        "another device with --device",
        info.name, !info.int64_atomics ? "cl_khr_int64_base_atomics" : "cl_khr_int64_extended_atomics"));
  auto get = [&](const char* name, ::cl::Kernel* k) -> Status {
    HOLOCAP_ASSIGN_OR_RETURN(*k, registry.GetKernel("warp_volume", name, {}));
    return OkStatus();
  };
  HOLOCAP_RETURN_IF_ERROR(get("warp_nodes", &w.warp_nodes_));
  HOLOCAP_RETURN_IF_ERROR(get("vertex_residuals", &w.residuals_));
  HOLOCAP_RETURN_IF_ERROR(get("zbuffer_depth", &w.zdepth_));
  HOLOCAP_RETURN_IF_ERROR(get("zbuffer_index", &w.zindex_));
  HOLOCAP_RETURN_IF_ERROR(get("skin_pixels", &w.skin_pixels_));
  HOLOCAP_RETURN_IF_ERROR(get("skin_key_voxels", &w.skin_voxels_));
  HOLOCAP_RETURN_IF_ERROR(get("warp_key_voxels", &w.warp_voxels_));
  HOLOCAP_RETURN_IF_ERROR(get("reset_replaced", &w.reset_replaced_));
  HOLOCAP_RETURN_IF_ERROR(get("fuse_key_view", &w.fuse_));
  HOLOCAP_RETURN_IF_ERROR(get("warp_cubes", &w.warp_cubes_));
  HOLOCAP_ASSIGN_OR_RETURN(
      w.votes_, cl::Buffer<cl_ulong>::Create(w.context_, static_cast<size_t>(data.options().max_bricks) * kBrickVoxels));
  HOLOCAP_ASSIGN_OR_RETURN(w.cube_count_, cl::Buffer<cl_int>::Create(w.context_, 1));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(w.context_, kWarpCandidates, &w.candidates_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(w.context_, 1, &w.candidate_counts_));
  return w;
}

Status WarpFusion::SetKey(const DeformationGraph& graph, const TsdfVolume& key) {
  if (graph.num_nodes() < 1) return InvalidArgumentError("WarpFusion::SetKey: the graph has no nodes");
  HOLOCAP_ASSIGN_OR_RETURN(key_bricks_, key.NumBricks());
  std::vector<cl_int> raw(static_cast<size_t>(std::max(key_bricks_, 1)) * 4, 0);
  if (key_bricks_ > 0) HOLOCAP_RETURN_IF_ERROR(key.brick_coords().Read(context_, std::span<cl_int>(raw.data(), 4 * key_bricks_)));
  std::vector<Eigen::Vector3i> coords(key_bricks_);
  for (int i = 0; i < key_bricks_; ++i) coords[i] = {raw[4 * i], raw[4 * i + 1], raw[4 * i + 2]};
  BrickCandidates cand = ComputeBrickCandidates(graph, coords, key.options().voxel_m, options_.skin_extra_radius_m);
  if (cand.nodes.empty()) cand.nodes.push_back(0);  // no zero-sized buffers
  HOLOCAP_ASSIGN_OR_RETURN(cand_offsets_, cl::Buffer<cl_int>::Create(context_, cand.offsets.size()));
  HOLOCAP_RETURN_IF_ERROR(cand_offsets_.Write(context_, std::span<const cl_int>(cand.offsets)));
  HOLOCAP_ASSIGN_OR_RETURN(cand_nodes_, cl::Buffer<cl_int>::Create(context_, cand.nodes.size()));
  HOLOCAP_RETURN_IF_ERROR(cand_nodes_.Write(context_, std::span<const cl_int>(cand.nodes)));
  const size_t voxels = static_cast<size_t>(std::max(key_bricks_, 1)) * kBrickVoxels;
  if (voxel_warped_.count() < voxels) {
    HOLOCAP_ASSIGN_OR_RETURN(voxel_warped_, cl::Buffer<cl::Float4>::Create(context_, voxels));
    HOLOCAP_ASSIGN_OR_RETURN(voxel_normals_, cl::Buffer<cl::Float4>::Create(context_, voxels));
    HOLOCAP_ASSIGN_OR_RETURN(voxel_nodes_, cl::Buffer<cl_int4>::Create(context_, voxels));
    HOLOCAP_ASSIGN_OR_RETURN(voxel_weights_, cl::Buffer<cl::Float4>::Create(context_, voxels));
    HOLOCAP_ASSIGN_OR_RETURN(cubes_, cl::Buffer<cl_int>::Create(context_, voxels));
  }
  num_nodes_ = graph.num_nodes();
  sigma_m_ = graph.skin_sigma_m;
  HOLOCAP_ASSIGN_OR_RETURN(nodes_, cl::Buffer<cl::Float4>::Create(context_, static_cast<size_t>(num_nodes_) * 4));
  HOLOCAP_ASSIGN_OR_RETURN(warped_nodes_, cl::Buffer<cl::Float4>::Create(context_, num_nodes_));
  HOLOCAP_ASSIGN_OR_RETURN(node_residuals_, cl::Buffer<cl_float>::Create(context_, num_nodes_));
  HOLOCAP_RETURN_IF_ERROR(node_residuals_.Fill(context_, 0.0f));
  // Key-space skinning of every key voxel (identity rows: only g_k is read).
  const std::vector<cl::Float4> rows = WarpNodeRows(graph, WarpField::Identity(num_nodes_));
  HOLOCAP_RETURN_IF_ERROR(nodes_.Write(context_, std::span<const cl::Float4>(rows)));
  const float radius = 3.0f * sigma_m_ + options_.skin_extra_radius_m;
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(skin_voxels_, key.brick_coords().get(), key.params_buffer().get(),
                                            cand_offsets_.get(), cand_nodes_.get(), nodes_.get(), radius * radius,
                                            1.0f / (2.0f * sigma_m_ * sigma_m_), static_cast<cl_int>(key_bricks_),
                                            voxel_nodes_.get(), voxel_weights_.get()));
  return cl::EnqueueRange(context_, skin_voxels_, static_cast<size_t>(key_bricks_) * kBrickVoxels);
}

Status WarpFusion::SetWarp(const DeformationGraph& graph, const WarpField& warp, std::span<const float> node_residuals) {
  if (graph.num_nodes() != num_nodes_ || warp.num_nodes() != num_nodes_)
    return InvalidArgumentError(fmt::format("WarpFusion::SetWarp: {} graph nodes and {} warp nodes, but SetKey saw {}",
                                            graph.num_nodes(), warp.num_nodes(), num_nodes_));
  if (!node_residuals.empty() && static_cast<int>(node_residuals.size()) != num_nodes_)
    return InvalidArgumentError(fmt::format("WarpFusion::SetWarp: {} node residuals for {} nodes",
                                            node_residuals.size(), num_nodes_));
  const std::vector<cl::Float4> rows = WarpNodeRows(graph, warp);
  HOLOCAP_RETURN_IF_ERROR(nodes_.Write(context_, std::span<const cl::Float4>(rows)));
  if (node_residuals.empty()) HOLOCAP_RETURN_IF_ERROR(node_residuals_.Fill(context_, 0.0f));
  else HOLOCAP_RETURN_IF_ERROR(node_residuals_.Write(context_, node_residuals));
  global_ = TransformRows(warp.global);
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(warp_nodes_, nodes_.get(), global_[0], global_[1], global_[2],
                                            static_cast<cl_int>(num_nodes_), warped_nodes_.get()));
  return cl::EnqueueRange(context_, warp_nodes_, num_nodes_);
}

Result<std::vector<float>> WarpFusion::VertexResiduals(const DeviceViews& views,
                                                       const cl::Buffer<cl::Float4>& warped_vertices,
                                                       const cl::Buffer<cl::Float4>& warped_normals, int num_vertices) {
  if (num_vertices < 1) return std::vector<float>{};
  if (warped_vertices.count() < static_cast<size_t>(num_vertices) ||
      warped_normals.count() < static_cast<size_t>(num_vertices))
    return InvalidArgumentError("WarpFusion::VertexResiduals: buffers hold fewer than num_vertices entries");
  HOLOCAP_ASSIGN_OR_RETURN(auto residual, cl::Buffer<cl_float>::Create(context_, num_vertices));
  HOLOCAP_RETURN_IF_ERROR(residual.Fill(context_, 2.0f));
  for (const DeviceView& view : views.views) {
    const ViewLevel& l = view.levels[0];
    const auto dw = TransformRows(view.world_T_depth.inverse());
    const auto wd = TransformRows(view.world_T_depth);
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(residuals_, warped_vertices.get(), warped_normals.get(),
                                              static_cast<cl_int>(num_vertices), l.depth_m.get(), l.normal.get(),
                                              l.camera_buffer.get(), dw[0], dw[1], dw[2], wd[0], wd[1], wd[2],
                                              options_.residual_mu_m, options_.residual_normal_min, residual.get()));
    HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, residuals_, num_vertices));
  }
  std::vector<float> out(num_vertices);
  HOLOCAP_RETURN_IF_ERROR(residual.Read(context_, std::span<float>(out)));
  return out;
}

Status WarpFusion::SkinPixels(const DeviceViews& views, const cl::Buffer<cl::Float4>& warped_vertices,
                              const cl::Buffer<cl::Float4>& warped_normals, int num_vertices,
                              const cl::Buffer<cl_int4>& vertex_nodes, const cl::Buffer<cl::Float4>& vertex_weights) {
  if (num_nodes_ < 1) return InvalidArgumentError("WarpFusion::SkinPixels: call SetKey and SetWarp first");
  pixels_.resize(views.views.size());
  const float radius = 3.0f * sigma_m_ + options_.skin_extra_radius_m;
  for (size_t v = 0; v < views.views.size(); ++v) {
    const ViewLevel& l = views.views[v].levels[0];
    const size_t n = static_cast<size_t>(l.width) * l.height;
    PixelSkin& p = pixels_[v];
    if (p.zbuf.count() != n) {
      HOLOCAP_ASSIGN_OR_RETURN(p.zbuf, cl::Buffer<cl_uint>::Create(context_, n));
      HOLOCAP_ASSIGN_OR_RETURN(p.zidx, cl::Buffer<cl_int>::Create(context_, n));
      HOLOCAP_ASSIGN_OR_RETURN(p.nodes, cl::Buffer<cl_int4>::Create(context_, n));
      HOLOCAP_ASSIGN_OR_RETURN(p.weights, cl::Buffer<cl::Float4>::Create(context_, n));
    }
    HOLOCAP_RETURN_IF_ERROR(p.zbuf.Fill(context_, 0xFFFFFFFFu));
    HOLOCAP_RETURN_IF_ERROR(p.zidx.Fill(context_, 0x7FFFFFFF));
    const auto dw = TransformRows(views.views[v].world_T_depth.inverse());
    const auto wd = TransformRows(views.views[v].world_T_depth);
    if (num_vertices > 0) {
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(zdepth_, warped_vertices.get(), warped_normals.get(),
                                                static_cast<cl_int>(num_vertices), l.camera_buffer.get(), dw[0], dw[1],
                                                dw[2], static_cast<cl_int>(options_.splat_px), p.zbuf.get()));
      HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, zdepth_, num_vertices));
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(zindex_, warped_vertices.get(), warped_normals.get(),
                                                static_cast<cl_int>(num_vertices), l.camera_buffer.get(), dw[0], dw[1],
                                                dw[2], static_cast<cl_int>(options_.splat_px), p.zbuf.get(),
                                                p.zidx.get()));
      HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, zindex_, num_vertices));
    }
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
        skin_pixels_, l.depth_m.get(), l.camera_buffer.get(), wd[0], wd[1], wd[2], p.zbuf.get(), p.zidx.get(),
        vertex_nodes.get(), vertex_weights.get(), warped_nodes_.get(), static_cast<cl_int>(num_nodes_),
        options_.association_m, radius * radius, 1.0f / (2.0f * sigma_m_ * sigma_m_), p.nodes.get(), p.weights.get()));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(
        context_.queue().enqueueNDRangeKernel(skin_pixels_, ::cl::NullRange, ::cl::NDRange(l.width, l.height))));
  }
  return OkStatus();
}

Status WarpFusion::FuseKey(const DeviceViews& views, TsdfVolume* key, WarpFusionReport* report) {
  if (key == nullptr) return InvalidArgumentError("WarpFusion::FuseKey: null key volume");
  if (pixels_.size() != views.views.size())
    return InvalidArgumentError("WarpFusion::FuseKey: call SkinPixels for these views first");
  WarpFusionReport scratch;
  WarpFusionReport& r = report ? *report : scratch;
  r.key_bricks = key_bricks_;
  if (key_bricks_ == 0) return OkStatus();
  const auto t0 = std::chrono::steady_clock::now();
  const cl_int num_voxels = key_bricks_ * kBrickVoxels;
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
      warp_voxels_, key->hash_keys().get(), key->hash_values().get(), key->voxels().get(), key->brick_coords().get(),
      key->params_buffer().get(), nodes_.get(), node_residuals_.get(), global_[0], global_[1], global_[2],
      options_.replace_residual, static_cast<cl_int>(key_bricks_), voxel_nodes_.get(), voxel_weights_.get(),
      voxel_warped_.get(), voxel_normals_.get()));
  HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, warp_voxels_, num_voxels));
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(reset_replaced_, voxel_warped_.get(), num_voxels, key->voxels().get()));
  HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, reset_replaced_, num_voxels));
  for (size_t v = 0; v < views.views.size(); ++v) {
    const DeviceView& view = views.views[v];
    const ViewLevel& l = view.levels[0];
    const auto dw = TransformRows(view.world_T_depth.inverse());
    const ::cl::Buffer& color = view.has_color ? view.color.get() : l.depth_m.get();  // unused without colour
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
        fuse_, key->voxels().get(), key->params_buffer().get(), voxel_warped_.get(), voxel_normals_.get(),
        voxel_nodes_.get(), voxel_weights_.get(), num_voxels, l.depth_m.get(), l.normal.get(), color,
        static_cast<cl_int>(view.has_color), pixels_[v].nodes.get(), pixels_[v].weights.get(), l.camera_buffer.get(),
        dw[0], dw[1], dw[2], options_.same_surface_min, options_.free_space_weight, options_.distance_ref_m));
    HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, fuse_, num_voxels));
  }
  HOLOCAP_RETURN_IF_ERROR(context_.Finish());
  r.fuse_ms = MillisecondsSince(t0);
  return OkStatus();
}

Status WarpFusion::WarpToData(const TsdfVolume& key, TsdfVolume* data, WarpFusionReport* report) {
  if (data == nullptr) return InvalidArgumentError("WarpFusion::WarpToData: null data volume");
  if (static_cast<size_t>(data->options().max_bricks) * kBrickVoxels > votes_.count())
    return InvalidArgumentError("WarpFusion::WarpToData: the data volume is larger than the one given to Create");
  WarpFusionReport scratch;
  WarpFusionReport& r = report ? *report : scratch;
  const auto t0 = std::chrono::steady_clock::now();
  if (key_bricks_ > 0) {
    HOLOCAP_RETURN_IF_ERROR(cube_count_.Fill(context_, 0));
    size_t items = static_cast<size_t>(key_bricks_) * kBrickVoxels / 8;  // mode 0: 8-voxel x-rows
    for (cl_int mode = 0; mode < 3; ++mode) {
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
          warp_cubes_, key.hash_keys().get(), key.hash_values().get(), key.voxels().get(), key.brick_coords().get(),
          key.params_buffer().get(), voxel_warped_.get(), static_cast<cl_int>(key_bricks_), options_.edge_min,
          options_.edge_max, mode, data->hash_keys().get(), data->hash_values().get(), data->brick_coords().get(),
          data->counters().get(), data->voxels().get(), data->params_buffer().get(), votes_.get(),
          options_.warped_weight_scale, cubes_.get(), cube_count_.get(), candidates_.get(), candidate_counts_.get()));
      HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, warp_cubes_, items));
      if (mode == 0) {
        // One int between the passes (not inside a solver iteration): sizes passes 1 and 2, and
        // the votes are reset only over the data bricks in use.
        cl_int n = 0;
        HOLOCAP_RETURN_IF_ERROR(cube_count_.Read(context_, std::span<cl_int>(&n, 1)));
        r.warped_cubes = n;
        items = static_cast<size_t>(n);
        // Passes 1 → 2: the data voxels each cube covers, with their values (kWarpCandidates per
        // cube, warp_volume.cl's WARP_CANDIDATES), so pass 2 writes the winners without
        // rasterising again.
        HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, kWarpCandidates * items, &candidates_));
        HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, items, &candidate_counts_));
        HOLOCAP_ASSIGN_OR_RETURN(const int used, data->NumBricks());
        if (used > 0)
          HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(context_.queue().enqueueFillBuffer(
              votes_.get(), ~cl_ulong{0}, 0, static_cast<size_t>(used) * kBrickVoxels * sizeof(cl_ulong))));
      }
    }
  }
  cl_int c[4];
  HOLOCAP_RETURN_IF_ERROR(data->counters().Read(context_, std::span<cl_int>(c, 4)));
  r.data_bricks = std::min(c[0], data->options().max_bricks);
  r.data_dropped = c[1];
  r.warp_ms = MillisecondsSince(t0);
  return OkStatus();
}

Result<std::vector<cl_int4>> WarpFusion::DownloadPixelNodes(int view) const {
  if (view < 0 || view >= static_cast<int>(pixels_.size())) return InvalidArgumentError("WarpFusion: no such view");
  return pixels_[view].nodes.Download(context_);
}
Result<std::vector<cl::Float4>> WarpFusion::DownloadPixelWeights(int view) const {
  if (view < 0 || view >= static_cast<int>(pixels_.size())) return InvalidArgumentError("WarpFusion: no such view");
  return pixels_[view].weights.Download(context_);
}

}  // namespace holocap::fusion
