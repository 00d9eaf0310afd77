// Pipeline's non-rigid half (`holocap reconstruct`): the frame flow documented in pipeline.h.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>

#include "server/pipeline.h"
#include "server/stage_timer.h"
#include "solver/device_graph.h"
#include "solver/device_warp_field.h"
#include "solver/heat_skinning.h"
#include "solver/non_rigid_solver.h"
#include "solver/warp_mesh.h"

namespace holocap::server {
namespace {


std::vector<cl::Float4> ToFloat4(const std::vector<Eigen::Vector3f>& v, float w) {
  std::vector<cl::Float4> out(v.size());
  for (size_t i = 0; i < v.size(); ++i) out[i] = {v[i].x(), v[i].y(), v[i].z(), w};
  return out;
}

bool HasDepth(const capture::FrameSet& set) {
  for (const capture::Frame& f : set.frames) {
    const auto& px = f.depth.counts;
    for (int y = 0; y < px.height(); ++y)
      for (int x = 0; x < px.width(); ++x)
        if (px.at(x, y) != 0) return true;
  }
  return false;
}

}  // namespace

struct Pipeline::NonRigidState {
  ReconstructOptions options;
  fusion::TsdfVolume data;  // the key volume is Pipeline::volume_
  fusion::WarpFusion fusion;
  std::unique_ptr<solver::CorrespondenceSource> source;
  bool has_key = false;
  bool after_reinit = false;  // the next tracked frame reports REINIT
  TriangleMesh key_mesh;
  fusion::DeformationGraph graph;         // on every key-mesh vertex
  fusion::DeformationGraph solver_graph;  // the same nodes, skinning of the solver's vertex subset
  std::vector<Eigen::Vector3f> solver_vertices, solver_normals;
  std::vector<float> solver_intensity;  // E_color's key luminances (empty when the key mesh has no colour)
  std::unique_ptr<solver::NonRigidSolver> nonrigid_solver;  // of this key's solver surface, reused per frame
  solver::DeviceGraph device_graph;
  solver::DeviceWarpField device_warp;
  cl::Buffer<cl::Float4> key_vertices, key_normals, warped_vertices, warped_normals;
  fusion::WarpField warp;
  std::optional<OutputStage> output;
  std::optional<fusion::DetailLayer> detail;
  fusion::WarpField detail_previous;  // the previous frame's warp in the current graph
};

Pipeline::Pipeline(cl::ProgramRegistry& registry, const calib::Rig& rig, const ScanOptions& options,
                   fusion::TsdfVolume volume, fusion::VolumeIntegrator integrator)
    : registry_(registry), rig_(rig), options_(options), volume_(std::move(volume)),
      integrator_(std::move(integrator)), streamer_(options.stream) {}

Pipeline::~Pipeline() = default;

std::string_view TrackingStateName(TrackingState state) {
  switch (state) {
    case TrackingState::kOk: return "OK";
    case TrackingState::kDegraded: return "DEGRADED";
    case TrackingState::kLost: return "LOST";
    case TrackingState::kReinit: return "REINIT";
  }
  return "unknown";
}

Status ReconstructOptions::Validate() const {
  HOLOCAP_RETURN_IF_ERROR(views.Validate());
  HOLOCAP_RETURN_IF_ERROR(volume.Validate());
  HOLOCAP_RETURN_IF_ERROR(integrate.Validate());
  HOLOCAP_RETURN_IF_ERROR(warp.Validate());
  HOLOCAP_RETURN_IF_ERROR(graph.Validate());
  HOLOCAP_RETURN_IF_ERROR(matching.Validate());
  HOLOCAP_RETURN_IF_ERROR(learned.Validate());
  if (solver_vertex_stride < 1)
    return InvalidArgumentError(fmt::format("reconstruct: solver_vertex_stride = {}: must be >= 1", solver_vertex_stride));
  if (!(rekey_error > 0 && rekey_error <= 1) || !(lost_error > 0 && lost_error <= 1))
    return InvalidArgumentError(fmt::format(
        "reconstruct: key_frame.rekey_error = {} and lost_error = {}: must be fractions in (0, 1]", rekey_error,
        lost_error));
  if (min_key_vertices < 1) return InvalidArgumentError("reconstruct: min_key_vertices must be >= 1");
  HOLOCAP_RETURN_IF_ERROR(detail_layer.Validate());
  return output.Validate();
}

Result<ReconstructOptions> ParseReconstructOptions(const ConfigNode& root) {
  ReconstructOptions o;
  HOLOCAP_RETURN_IF_ERROR(
      root.CheckKnownKeys({"fusion", "views", "graph", "tracking", "warp_fusion", "key_frame", "output", "atlas",
                           "refine", "detail"}));
  if (root.Has("fusion")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode f, root.Child("fusion"));
    HOLOCAP_RETURN_IF_ERROR(
        f.CheckKnownKeys({"voxel_m", "truncation_m", "max_weight", "color_max_weight", "max_bricks", "allocation_stride"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.voxel_m, f.GetOr<float>("voxel_m", o.volume.voxel_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.truncation_m, f.GetOr<float>("truncation_m", 5 * o.volume.voxel_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.max_weight, f.GetOr<float>("max_weight", o.volume.max_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.color_max_weight,
                             f.GetOr<float>("color_max_weight", o.volume.color_max_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.max_bricks, f.GetOr<int>("max_bricks", o.volume.max_bricks));
    HOLOCAP_ASSIGN_OR_RETURN(o.integrate.allocation_stride,
                             f.GetOr<int>("allocation_stride", o.integrate.allocation_stride));
    o.warp.residual_mu_m = o.volume.truncation_m;
    o.warp.skin_extra_radius_m = o.volume.truncation_m;
  }
  if (root.Has("views")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode v, root.Child("views"));
    HOLOCAP_RETURN_IF_ERROR(v.CheckKnownKeys({"bilateral", "use_masks"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.views.bilateral, v.GetOr<bool>("bilateral", o.views.bilateral));
    HOLOCAP_ASSIGN_OR_RETURN(o.views.use_masks, v.GetOr<bool>("use_masks", o.views.use_masks));
  }
  if (root.Has("graph")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode g, root.Child("graph"));
    HOLOCAP_RETURN_IF_ERROR(g.CheckKnownKeys({"node_spacing_m", "max_nodes", "heat_skinning", "geodesic_ratio"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.graph.node_spacing_m, g.GetOr<float>("node_spacing_m", o.graph.node_spacing_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.graph.max_nodes, g.GetOr<int>("max_nodes", o.graph.max_nodes));
    HOLOCAP_ASSIGN_OR_RETURN(o.heat_skinning, g.GetOr<bool>("heat_skinning", o.heat_skinning));
    HOLOCAP_ASSIGN_OR_RETURN(o.graph.max_geodesic_ratio, g.GetOr<float>("geodesic_ratio", o.graph.max_geodesic_ratio));
  }
  if (root.Has("tracking")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode t, root.Child("tracking"));
    HOLOCAP_RETURN_IF_ERROR(t.CheckKnownKeys({"correspondences", "forward", "backward", "final", "solver_vertex_stride",
                                              "data_stride_px", "reg_weight", "data_weight", "source_weight", "refresh_source",
                                              "learned", "recovery", "rigid_iterations", "pcg_iterations", "backward_distance_gate_m",
                                              "hull_weight", "hull_radius_px", "color_weight", "color_tau"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.correspondences, t.GetOr<std::string>("correspondences", o.correspondences));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.schedule.forward, t.GetOr<int>("forward", o.matching.schedule.forward));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.schedule.backward, t.GetOr<int>("backward", o.matching.schedule.backward));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.schedule.final, t.GetOr<int>("final", o.matching.schedule.final));
    HOLOCAP_ASSIGN_OR_RETURN(o.solver_vertex_stride, t.GetOr<int>("solver_vertex_stride", o.solver_vertex_stride));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.data_stride_px, t.GetOr<int>("data_stride_px", o.matching.data_stride_px));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.solve.reg_weight, t.GetOr<float>("reg_weight", o.matching.solve.reg_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.solve.data_weight, t.GetOr<float>("data_weight", o.matching.solve.data_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.solve.hull_weight, t.GetOr<float>("hull_weight", o.matching.solve.hull_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.solve.hull_radius_px,
                             t.GetOr<int>("hull_radius_px", o.matching.solve.hull_radius_px));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.solve.color_weight, t.GetOr<float>("color_weight", o.matching.solve.color_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.solve.color_tau, t.GetOr<float>("color_tau", o.matching.solve.color_tau));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.source_weight,
                             t.GetOr<float>("source_weight", o.matching.source_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.refresh_source, t.GetOr<bool>("refresh_source", o.matching.refresh_source));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.backward_distance_gate_m,
                             t.GetOr<float>("backward_distance_gate_m", o.matching.backward_distance_gate_m));
    if (t.Has("recovery")) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode r, t.Child("recovery"));
      HOLOCAP_RETURN_IF_ERROR(
          r.CheckKnownKeys({"min_fit", "fit_gate_m", "margin", "source_weight", "forward", "backward", "final", "pairs"}));
      solver::MatchingOptions& m = o.matching;
      HOLOCAP_ASSIGN_OR_RETURN(m.recovery_min_fit, r.GetOr<float>("min_fit", m.recovery_min_fit));
      HOLOCAP_ASSIGN_OR_RETURN(m.fit_gate_m, r.GetOr<float>("fit_gate_m", m.fit_gate_m));
      HOLOCAP_ASSIGN_OR_RETURN(m.recovery_margin, r.GetOr<float>("margin", m.recovery_margin));
      HOLOCAP_ASSIGN_OR_RETURN(m.recovery_source_weight, r.GetOr<float>("source_weight", m.recovery_source_weight));
      HOLOCAP_ASSIGN_OR_RETURN(m.recovery_schedule.forward, r.GetOr<int>("forward", m.recovery_schedule.forward));
      HOLOCAP_ASSIGN_OR_RETURN(m.recovery_schedule.backward, r.GetOr<int>("backward", m.recovery_schedule.backward));
      HOLOCAP_ASSIGN_OR_RETURN(m.recovery_schedule.final, r.GetOr<int>("final", m.recovery_schedule.final));
      HOLOCAP_ASSIGN_OR_RETURN(m.recovery_schedule.pairs, r.GetOr<int>("pairs", m.recovery_schedule.pairs));
      HOLOCAP_RETURN_IF_ERROR(r.Locate(m.Validate()));
    }
    if (t.Has("learned")) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode l, t.Child("learned"));
      HOLOCAP_RETURN_IF_ERROR(l.CheckKnownKeys({"gate_m", "normal_gate", "ratio", "mutual", "consistency_radius_m",
                                                "consistency_tol_m", "consistency_rel", "consistency_support"}));
      HOLOCAP_ASSIGN_OR_RETURN(o.learned.gate_m, l.GetOr<float>("gate_m", o.learned.gate_m));
      HOLOCAP_ASSIGN_OR_RETURN(o.learned.normal_gate, l.GetOr<float>("normal_gate", o.learned.normal_gate));
      HOLOCAP_ASSIGN_OR_RETURN(o.learned.ratio, l.GetOr<float>("ratio", o.learned.ratio));
      HOLOCAP_ASSIGN_OR_RETURN(o.learned.mutual, l.GetOr<bool>("mutual", o.learned.mutual));
      HOLOCAP_ASSIGN_OR_RETURN(o.learned.consistency_radius_m,
                               l.GetOr<float>("consistency_radius_m", o.learned.consistency_radius_m));
      HOLOCAP_ASSIGN_OR_RETURN(o.learned.consistency_tol_m, l.GetOr<float>("consistency_tol_m", o.learned.consistency_tol_m));
      HOLOCAP_ASSIGN_OR_RETURN(o.learned.consistency_rel, l.GetOr<float>("consistency_rel", o.learned.consistency_rel));
      HOLOCAP_ASSIGN_OR_RETURN(o.learned.consistency_support,
                               l.GetOr<int>("consistency_support", o.learned.consistency_support));
      HOLOCAP_RETURN_IF_ERROR(l.Locate(o.learned.Validate()));
    }
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.rigid_iterations, t.GetOr<int>("rigid_iterations", o.matching.rigid_iterations));
    HOLOCAP_ASSIGN_OR_RETURN(o.matching.solve.pcg_iterations,
                             t.GetOr<int>("pcg_iterations", o.matching.solve.pcg_iterations));
  }
  if (root.Has("warp_fusion")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode w, root.Child("warp_fusion"));
    HOLOCAP_RETURN_IF_ERROR(w.CheckKnownKeys({"same_surface_min", "association_m", "free_space_weight",
                                              "replace_residual", "edge_min", "edge_max", "warped_weight_scale"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.warp.same_surface_min, w.GetOr<float>("same_surface_min", o.warp.same_surface_min));
    HOLOCAP_ASSIGN_OR_RETURN(o.warp.association_m, w.GetOr<float>("association_m", o.warp.association_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.warp.free_space_weight, w.GetOr<float>("free_space_weight", o.warp.free_space_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.warp.replace_residual, w.GetOr<float>("replace_residual", o.warp.replace_residual));
    HOLOCAP_ASSIGN_OR_RETURN(o.warp.edge_min, w.GetOr<float>("edge_min", o.warp.edge_min));
    HOLOCAP_ASSIGN_OR_RETURN(o.warp.edge_max, w.GetOr<float>("edge_max", o.warp.edge_max));
    HOLOCAP_ASSIGN_OR_RETURN(o.warp.warped_weight_scale,
                             w.GetOr<float>("warped_weight_scale", o.warp.warped_weight_scale));
  }
  if (root.Has("key_frame")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode k, root.Child("key_frame"));
    HOLOCAP_RETURN_IF_ERROR(k.CheckKnownKeys({"rekey_error", "lost_error", "min_key_vertices"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.rekey_error, k.GetOr<float>("rekey_error", o.rekey_error));
    HOLOCAP_ASSIGN_OR_RETURN(o.lost_error, k.GetOr<float>("lost_error", o.lost_error));
    HOLOCAP_ASSIGN_OR_RETURN(o.min_key_vertices, k.GetOr<int>("min_key_vertices", o.min_key_vertices));
  }
  if (root.Has("output")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode out, root.Child("output"));
    HOLOCAP_RETURN_IF_ERROR(out.CheckKnownKeys({"max_triangles", "texture"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.output.max_triangles, out.GetOr<int64_t>("max_triangles", o.output.max_triangles));
    HOLOCAP_ASSIGN_OR_RETURN(o.output.texture, out.GetOr<bool>("texture", o.output.texture));
  }
  if (root.Has("atlas")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode a, root.Child("atlas"));
    HOLOCAP_RETURN_IF_ERROR(a.CheckKnownKeys({"square_texels", "atlas_size", "max_atlas_size", "normal_exponent",
                                              "min_normal_dot", "visibility_tolerance_m", "discontinuity_radius_px",
                                              "discontinuity_step_px", "discontinuity_tolerance_m",
                                              "min_relative_weight"}));
    atlas::AtlasOptions& t = o.output.atlas;
    HOLOCAP_ASSIGN_OR_RETURN(t.layout.square_texels, a.GetOr<int>("square_texels", t.layout.square_texels));
    HOLOCAP_ASSIGN_OR_RETURN(t.layout.atlas_size, a.GetOr<int>("atlas_size", t.layout.atlas_size));
    HOLOCAP_ASSIGN_OR_RETURN(t.layout.max_atlas_size, a.GetOr<int>("max_atlas_size", t.layout.max_atlas_size));
    HOLOCAP_ASSIGN_OR_RETURN(t.normal_exponent, a.GetOr<float>("normal_exponent", t.normal_exponent));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_normal_dot, a.GetOr<float>("min_normal_dot", t.min_normal_dot));
    HOLOCAP_ASSIGN_OR_RETURN(t.visibility_tolerance_m, a.GetOr<float>("visibility_tolerance_m", t.visibility_tolerance_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.discontinuity_radius_px, a.GetOr<int>("discontinuity_radius_px", t.discontinuity_radius_px));
    HOLOCAP_ASSIGN_OR_RETURN(t.discontinuity_step_px, a.GetOr<int>("discontinuity_step_px", t.discontinuity_step_px));
    HOLOCAP_ASSIGN_OR_RETURN(t.discontinuity_tolerance_m,
                             a.GetOr<float>("discontinuity_tolerance_m", t.discontinuity_tolerance_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_relative_weight, a.GetOr<float>("min_relative_weight", t.min_relative_weight));
  }
  if (root.Has("refine")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode f, root.Child("refine"));
    HOLOCAP_RETURN_IF_ERROR(f.CheckKnownKeys({"enabled", "range_m", "steps", "patch_m", "min_contrast",
                                              "min_distinctness", "min_normal_dot", "visibility_tolerance_m",
                                              "min_views", "smooth_weight", "smooth_iterations"}));
    atlas::RefineOptions& t = o.output.refine;
    HOLOCAP_ASSIGN_OR_RETURN(t.enabled, f.GetOr<bool>("enabled", t.enabled));
    HOLOCAP_ASSIGN_OR_RETURN(t.range_m, f.GetOr<float>("range_m", t.range_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.steps, f.GetOr<int>("steps", t.steps));
    HOLOCAP_ASSIGN_OR_RETURN(t.patch_m, f.GetOr<float>("patch_m", t.patch_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_contrast, f.GetOr<float>("min_contrast", t.min_contrast));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_distinctness, f.GetOr<float>("min_distinctness", t.min_distinctness));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_normal_dot, f.GetOr<float>("min_normal_dot", t.min_normal_dot));
    HOLOCAP_ASSIGN_OR_RETURN(t.visibility_tolerance_m, f.GetOr<float>("visibility_tolerance_m", t.visibility_tolerance_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_views, f.GetOr<int>("min_views", t.min_views));
    HOLOCAP_ASSIGN_OR_RETURN(t.smooth_weight, f.GetOr<float>("smooth_weight", t.smooth_weight));
    HOLOCAP_ASSIGN_OR_RETURN(t.smooth_iterations, f.GetOr<int>("smooth_iterations", t.smooth_iterations));
  }
  if (root.Has("detail")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode d, root.Child("detail"));
    HOLOCAP_RETURN_IF_ERROR(d.CheckKnownKeys({"enabled", "samples", "spacing_m", "truncation_m", "max_weight",
                                              "min_weight", "min_incidence", "max_rays", "splat_px", "normal_exponent",
                                              "min_normal_dot", "visibility_m", "max_offset_m", "edge_radius_px",
                                              "edge_step_m"}));
    fusion::DetailLayerOptions& t = o.detail_layer;
    HOLOCAP_ASSIGN_OR_RETURN(o.detail, d.GetOr<bool>("enabled", o.detail));
    HOLOCAP_ASSIGN_OR_RETURN(t.samples, d.GetOr<int>("samples", t.samples));
    HOLOCAP_ASSIGN_OR_RETURN(t.spacing_m, d.GetOr<float>("spacing_m", t.spacing_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.truncation_m, d.GetOr<float>("truncation_m", t.truncation_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.max_weight, d.GetOr<float>("max_weight", t.max_weight));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_weight, d.GetOr<float>("min_weight", t.min_weight));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_incidence, d.GetOr<float>("min_incidence", t.min_incidence));
    HOLOCAP_ASSIGN_OR_RETURN(t.max_rays, d.GetOr<int>("max_rays", t.max_rays));
    HOLOCAP_ASSIGN_OR_RETURN(t.splat_px, d.GetOr<int>("splat_px", t.splat_px));
    HOLOCAP_ASSIGN_OR_RETURN(t.normal_exponent, d.GetOr<float>("normal_exponent", t.normal_exponent));
    HOLOCAP_ASSIGN_OR_RETURN(t.min_normal_dot, d.GetOr<float>("min_normal_dot", t.min_normal_dot));
    HOLOCAP_ASSIGN_OR_RETURN(t.visibility_m, d.GetOr<float>("visibility_m", t.visibility_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.max_offset_m, d.GetOr<float>("max_offset_m", t.max_offset_m));
    HOLOCAP_ASSIGN_OR_RETURN(t.edge_radius_px, d.GetOr<int>("edge_radius_px", t.edge_radius_px));
    HOLOCAP_ASSIGN_OR_RETURN(t.edge_step_m, d.GetOr<float>("edge_step_m", t.edge_step_m));
  }
  if (Status s = o.Validate(); !s.ok()) return root.Locate(s);
  return o;
}

Result<std::unique_ptr<Pipeline>> Pipeline::CreateReconstruct(cl::ProgramRegistry& registry, const calib::Rig& rig,
                                                              const ReconstructOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  ScanOptions scan;
  scan.views = options.views;
  scan.volume = options.volume;
  scan.integrate = options.integrate;
  scan.streaming = false;
  HOLOCAP_ASSIGN_OR_RETURN(fusion::TsdfVolume key, fusion::TsdfVolume::Create(registry, options.volume));
  HOLOCAP_ASSIGN_OR_RETURN(fusion::TsdfVolume data, fusion::TsdfVolume::Create(registry, options.volume));
  HOLOCAP_ASSIGN_OR_RETURN(fusion::VolumeIntegrator integrator, fusion::VolumeIntegrator::Create(registry, key));
  HOLOCAP_ASSIGN_OR_RETURN(fusion::WarpFusion wf, fusion::WarpFusion::Create(registry, key, data, options.warp));
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<solver::CorrespondenceSource> source,
                           solver::MakeCorrespondenceSource(options.correspondences, options.learned));
  std::unique_ptr<Pipeline> p(new Pipeline(registry, rig, scan, std::move(key), std::move(integrator)));
  p->nonrigid_ = std::make_unique<NonRigidState>(
      NonRigidState{.options = options, .data = std::move(data), .fusion = std::move(wf), .source = std::move(source)});
  HOLOCAP_ASSIGN_OR_RETURN(OutputStage output, OutputStage::Create(registry, options.output));
  p->nonrigid_->output = std::move(output);
  if (options.detail) {
    HOLOCAP_ASSIGN_OR_RETURN(fusion::DetailLayer detail, fusion::DetailLayer::Create(registry, options.detail_layer));
    p->nonrigid_->detail = std::move(detail);
  }
  return p;
}

Status Pipeline::UpdateDetail(const TriangleMesh& mesh, const fusion::WarpField* warp, FrameReport* report) {
  NonRigidState& st = *nonrigid_;
  if (!st.detail) return OkStatus();
  if (warp == nullptr) {
    // A key (re-)initialisation: the layer starts again from this frame's depth.
    st.detail->Reset();
    HOLOCAP_RETURN_IF_ERROR(st.detail->Update(views_, mesh, nullptr, &report->detail));
    st.detail_previous = fusion::WarpField::Identity(st.graph.num_nodes());
    return OkStatus();
  }
  if (st.fusion.skinned_views() != static_cast<int>(views_.views.size()))
    return InternalError("Pipeline::UpdateDetail: the views were not skinned this frame");
  fusion::DetailMotion motion{.graph = &st.graph, .current = warp, .previous = &st.detail_previous};
  for (size_t v = 0; v < views_.views.size(); ++v) {
    motion.pixel_nodes.push_back(&st.fusion.pixel_nodes(static_cast<int>(v)));
    motion.pixel_weights.push_back(&st.fusion.pixel_weights(static_cast<int>(v)));
  }
  return st.detail->Update(views_, mesh, &motion, &report->detail);
}

Status Pipeline::SetKeyFromMesh(TriangleMesh key_mesh, FrameReport* report) {
  NonRigidState& st = *nonrigid_;
  const ReconstructOptions& o = st.options;
  const cl::Context& ctx = registry_.context();
  if (static_cast<int>(key_mesh.vertices.size()) < o.min_key_vertices)
    return UnavailableError(fmt::format("the key mesh has {} vertices (fewer than key_frame.min_key_vertices = {})",
                                        key_mesh.vertices.size(), o.min_key_vertices));
  HOLOCAP_ASSIGN_OR_RETURN(st.graph, solver::BuildDeformationGraph(key_mesh, o.graph));
  if (o.heat_skinning) {
    if (Status s = solver::ComputeHeatSkinning(key_mesh, {}, &st.graph); !s.ok()) {
      spdlog::warn("heat skinning failed ({}); keeping Euclidean skinning for this key", s.ToString());
      HOLOCAP_ASSIGN_OR_RETURN(st.graph, solver::BuildDeformationGraph(key_mesh, o.graph));
    }
  }
  // The solver's vertex subset.
  st.nonrigid_solver.reset();  // built by the first TrackNonRigid on this key
  st.solver_graph = st.graph;
  st.solver_graph.vertex_nodes.clear();
  st.solver_graph.vertex_weights.clear();
  st.solver_vertices.clear();
  st.solver_normals.clear();
  st.solver_intensity.clear();
  const std::vector<float> luminance = solver::KeyLuminance(key_mesh.colors);
  for (size_t i = 0; i < key_mesh.vertices.size(); i += o.solver_vertex_stride) {
    st.solver_vertices.push_back(key_mesh.vertices[i]);
    st.solver_normals.push_back(key_mesh.normals[i]);
    if (!luminance.empty()) st.solver_intensity.push_back(luminance[i]);
    st.solver_graph.vertex_nodes.push_back(st.graph.vertex_nodes[i]);
    st.solver_graph.vertex_weights.push_back(st.graph.vertex_weights[i]);
  }
  HOLOCAP_ASSIGN_OR_RETURN(st.device_graph, solver::DeviceGraph::Upload(ctx, st.graph));
  HOLOCAP_ASSIGN_OR_RETURN(st.device_warp, solver::DeviceWarpField::Create(ctx, st.graph.num_nodes()));
  const size_t n = key_mesh.vertices.size();
  HOLOCAP_ASSIGN_OR_RETURN(st.key_vertices, cl::Buffer<cl::Float4>::Create(ctx, n));
  HOLOCAP_ASSIGN_OR_RETURN(st.key_normals, cl::Buffer<cl::Float4>::Create(ctx, n));
  HOLOCAP_ASSIGN_OR_RETURN(st.warped_vertices, cl::Buffer<cl::Float4>::Create(ctx, n));
  HOLOCAP_ASSIGN_OR_RETURN(st.warped_normals, cl::Buffer<cl::Float4>::Create(ctx, n));
  const std::vector<cl::Float4> v4 = ToFloat4(key_mesh.vertices, 1.0f), n4 = ToFloat4(key_mesh.normals, 0.0f);
  HOLOCAP_RETURN_IF_ERROR(st.key_vertices.Write(ctx, std::span<const cl::Float4>(v4)));
  HOLOCAP_RETURN_IF_ERROR(st.key_normals.Write(ctx, std::span<const cl::Float4>(n4)));
  HOLOCAP_RETURN_IF_ERROR(st.fusion.SetKey(st.graph, volume_));
  st.warp = fusion::WarpField::Identity(st.graph.num_nodes());
  st.key_mesh = std::move(key_mesh);
  st.has_key = true;
  if (report) {
    report->key_vertices = static_cast<int>(st.key_mesh.vertices.size());
    report->nodes = st.graph.num_nodes();
  }
  return OkStatus();
}

Status Pipeline::InitKey(const capture::FrameSet& frame_set, FrameReport* report, TriangleMesh* mesh) {
  (void)frame_set;
  NonRigidState& st = *nonrigid_;
  st.has_key = false;
  HOLOCAP_RETURN_IF_ERROR(volume_.Reset());
  HOLOCAP_RETURN_IF_ERROR(integrator_.Integrate(views_, st.options.integrate, &volume_, &report->integrate));
  HOLOCAP_ASSIGN_OR_RETURN(*mesh, fusion::ExtractMesh(registry_, volume_, st.options.mesh));
  return SetKeyFromMesh(*mesh, report);
}

Result<FrameReport> Pipeline::ProcessFrame(const capture::FrameSet& frame_set, double timestamp_s, TriangleMesh* mesh) {
  if (!nonrigid_) return InvalidArgumentError("Pipeline::ProcessFrame: create the pipeline with CreateReconstruct");
  if (mesh == nullptr) return InvalidArgumentError("Pipeline::ProcessFrame: null mesh");
  HOLOCAP_ASSIGN_OR_RETURN(FrameReport r, TrackAndFuse(frame_set, timestamp_s, mesh));
  if (nonrigid_->detail && r.detail.rays > 0 && !mesh->empty()) {
    // After the key-frame step, so the key mesh stays the volume's surface.
    HOLOCAP_RETURN_IF_ERROR(nonrigid_->detail->Apply(views_, mesh, &r.detail));
    r.stage_ms["detail"] += r.detail.apply_ms;
  }
  HOLOCAP_RETURN_IF_ERROR(nonrigid_->output->Run(views_, rig_, mesh, &r.stage_ms, &r.refine));
  return r;
}

Result<FrameReport> Pipeline::TrackAndFuse(const capture::FrameSet& frame_set, double timestamp_s, TriangleMesh* mesh) {
  NonRigidState& st = *nonrigid_;
  const ReconstructOptions& o = st.options;
  FrameReport r;
  r.frame = frame_set.index;
  r.timestamp_s = timestamp_s;
  if (!HasDepth(frame_set))
    return InvalidArgumentError(fmt::format("frame {}: no view has any valid depth pixel ({} views present)",
                                            frame_set.index, frame_set.frames.size()));
  StageTimer timer(registry_.context(), &r.stage_ms);
  HOLOCAP_RETURN_IF_ERROR(fusion::BuildViews(registry_, frame_set, rig_, o.views, &views_));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("views"));

  if (!st.has_key) {
    if (Status s = InitKey(frame_set, &r, mesh); !s.ok()) {
      if (s.code() != StatusCode::kUnavailable) return s;
      // Too little surface to start from (a nearly empty frame): nothing to track against yet.
      r.tracking = TrackingState::kLost;
      r.message = "no key yet: " + s.message();
      mesh->vertices.clear();
      mesh->triangles.clear();
      st.after_reinit = true;
      if (st.detail) st.detail->Reset();
      return r;
    }
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("key"));
    HOLOCAP_RETURN_IF_ERROR(UpdateDetail(*mesh, nullptr, &r));
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("detail"));
    r.key_event = st.after_reinit ? "reinit" : "init";
    r.tracking = st.after_reinit ? TrackingState::kReinit : TrackingState::kOk;
    st.after_reinit = false;
    return r;
  }
  r.key_vertices = static_cast<int>(st.key_mesh.vertices.size());
  r.nodes = st.graph.num_nodes();

  // Track key → data.
  fusion::WarpField warp = st.warp;
  HOLOCAP_RETURN_IF_ERROR(solver::TrackNonRigid(registry_, st.solver_vertices, st.solver_normals, st.solver_graph,
                                                views_, st.source.get(), o.matching, &warp, &r.matching,
                                                &st.nonrigid_solver, nullptr, st.solver_intensity));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("track"));
  std::string failure = r.matching.failure;

  // §8 residuals of the warped key mesh, the alignment error and the node residuals.
  std::vector<float> node_residuals;
  if (failure.empty()) {
    const cl::Context& ctx = registry_.context();
    HOLOCAP_RETURN_IF_ERROR(st.device_warp.Write(ctx, warp));
    HOLOCAP_RETURN_IF_ERROR(solver::WarpMesh(registry_, st.device_graph, st.device_warp, st.key_vertices,
                                             &st.key_normals, &st.warped_vertices, &st.warped_normals));
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<float> res,
                             st.fusion.VertexResiduals(views_, st.warped_vertices, st.warped_normals,
                                                       static_cast<int>(st.key_mesh.vertices.size())));
    std::vector<double> acc(st.graph.num_nodes(), 0.0), wsum(st.graph.num_nodes(), 0.0);
    int observed = 0, bad = 0;
    double sum = 0;
    for (size_t i = 0; i < res.size(); ++i) {
      if (res[i] > 1.0f) continue;  // no view saw it
      ++observed;
      sum += res[i];
      if (res[i] >= o.warp.replace_residual) ++bad;
      for (int s = 0; s < fusion::kSkinNeighbours; ++s) {
        const int k = st.graph.vertex_nodes[i][s];
        if (k < 0) continue;
        const double w = std::sqrt(std::max(0.0f, st.graph.vertex_weights[i][s]));
        acc[k] += w * res[i];
        wsum[k] += w;
      }
    }
    node_residuals.resize(st.graph.num_nodes());
    for (int k = 0; k < st.graph.num_nodes(); ++k)
      node_residuals[k] = wsum[k] > 0 ? static_cast<float>(acc[k] / wsum[k]) : 0.0f;
    r.observed_vertices = observed;
    r.mean_residual = observed > 0 ? sum / observed : 1.0;
    r.alignment_error = observed > 0 ? static_cast<double>(bad) / observed : 1.0;
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("residuals"));
    if (observed == 0) failure = "no view sees the warped key surface";
    else if (r.alignment_error >= o.lost_error)
      failure = fmt::format("alignment error {:.3f} (fraction of key vertices with residual >= {}) reached "
                            "key_frame.lost_error = {}", r.alignment_error, o.warp.replace_residual, o.lost_error);
  }

  if (!failure.empty()) {
    // LOST: re-initialise from the current depth instead of drifting.
    r.tracking = TrackingState::kLost;
    r.message = failure;
    r.key_event = "reinit";
    if (Status s = InitKey(frame_set, &r, mesh); !s.ok()) {
      if (s.code() != StatusCode::kUnavailable) return s;
      r.message += "; re-initialisation failed: " + s.message();
      st.has_key = false;
      if (st.detail) st.detail->Reset();
    }
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("key"));
    if (st.has_key) {
      HOLOCAP_RETURN_IF_ERROR(UpdateDetail(*mesh, nullptr, &r));
      HOLOCAP_RETURN_IF_ERROR(timer.Mark("detail"));
    }
    st.after_reinit = true;
    return r;
  }
  st.warp = warp;
  r.tracking = st.after_reinit ? TrackingState::kReinit
                               : (r.alignment_error >= o.rekey_error ? TrackingState::kDegraded : TrackingState::kOk);
  st.after_reinit = false;

  // Fuse the data into the key volume through the warp, then warp the key to the data pose.
  HOLOCAP_RETURN_IF_ERROR(st.fusion.SetWarp(st.graph, warp, node_residuals));
  HOLOCAP_RETURN_IF_ERROR(st.fusion.SkinPixels(views_, st.warped_vertices, st.warped_normals,
                                               static_cast<int>(st.key_mesh.vertices.size()),
                                               st.device_graph.vertex_nodes, st.device_graph.vertex_weights));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("skin"));
  HOLOCAP_RETURN_IF_ERROR(st.fusion.FuseKey(views_, &volume_, &r.warp));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("fuse"));
  HOLOCAP_RETURN_IF_ERROR(st.data.Clear());
  HOLOCAP_RETURN_IF_ERROR(st.fusion.WarpToData(volume_, &st.data, &r.warp));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("warp"));
  HOLOCAP_RETURN_IF_ERROR(integrator_.Integrate(views_, o.integrate, &st.data, &r.integrate));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("blend"));
  HOLOCAP_ASSIGN_OR_RETURN(*mesh, fusion::ExtractMesh(registry_, st.data, o.mesh));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("mesh"));
  HOLOCAP_RETURN_IF_ERROR(UpdateDetail(*mesh, &warp, &r));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("detail"));
  st.detail_previous = warp;

  if (r.alignment_error >= o.rekey_error) {
    // Key frame: the data volume becomes the key volume, its mesh the key mesh.
    std::swap(volume_, st.data);
    if (Status s = SetKeyFromMesh(*mesh, nullptr); !s.ok()) {
      if (s.code() != StatusCode::kUnavailable) return s;
      spdlog::warn("frame {}: new key rejected ({}); re-initialising at the next frame", r.frame, s.message());
      st.has_key = false;
    }
    r.key_event = "rekey";
    // The new key is this frame's surface: the next frame's motion starts from the identity.
    if (st.has_key) st.detail_previous = fusion::WarpField::Identity(st.graph.num_nodes());
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("key"));
  }
  return r;
}

}  // namespace holocap::server
