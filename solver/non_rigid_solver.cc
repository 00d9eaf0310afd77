// NonRigidSolver: checks, per-frame problem set-up and backend dispatch. See solver/non_rigid_solver.h.
#include "solver/non_rigid_solver.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/elapsed.h"
#include "solver/align_non_rigid.h"

namespace holocap::solver {
namespace {
void NotRun(SolveReport* report, std::string why) {
  report->converged = false;
  report->termination = SolveTermination::kNotRun;
  report->failure = std::move(why);
}

Status CheckWarp(const fusion::WarpField& warp, int num_nodes) {
  if (warp.num_nodes() != num_nodes || static_cast<int>(warp.node_translations.size()) != num_nodes)
    return InvalidArgumentError(fmt::format("AlignNonRigid: warp has {} nodes but the graph has {}; start from "
                                            "fusion::WarpField::Identity(graph.num_nodes())", warp.num_nodes(), num_nodes));
  if (!warp.global.matrix().allFinite() || !IsRigid(warp.global.matrix(), 1e-4))
    return InvalidArgumentError("AlignNonRigid: warp.global is not a finite rigid transform");
  for (int k = 0; k < num_nodes; ++k)
    if (!warp.node_rotations[k].allFinite() || !warp.node_translations[k].allFinite())
      return InvalidArgumentError(fmt::format("AlignNonRigid: warp node {} is not finite", k));
  return OkStatus();
}

}  // namespace

NonRigidSolver::NonRigidSolver(cl::ProgramRegistry& registry, fusion::DeformationGraph graph)
    : registry_(&registry), graph_(std::move(graph)) {}

Result<std::unique_ptr<NonRigidSolver>> NonRigidSolver::Create(cl::ProgramRegistry& registry,
                                                               std::span<const Eigen::Vector3f> key_vertices,
                                                               std::span<const Eigen::Vector3f> key_normals,
                                                               const fusion::DeformationGraph& graph,
                                                               std::span<const float> key_intensity) {
  if (key_vertices.empty() || graph.num_nodes() == 0)
    return InvalidArgumentError("NonRigidSolver: the key surface needs vertices and the graph nodes");
  if (key_normals.size() != key_vertices.size() || graph.num_vertices() != static_cast<int>(key_vertices.size()))
    return InvalidArgumentError(fmt::format("AlignNonRigid: {} key vertices, {} normals and {} skinned graph vertices "
                                            "must all be equal; build the graph from this key mesh",
                                            key_vertices.size(), key_normals.size(), graph.num_vertices()));
  for (size_t v = 0; v < key_vertices.size(); ++v)
    if (!key_vertices[v].allFinite() || !key_normals[v].allFinite())
      return InvalidArgumentError(fmt::format("AlignNonRigid: key vertex or normal {} is not finite", v));
  std::unique_ptr<NonRigidSolver> s(new NonRigidSolver(registry, graph));
  HOLOCAP_ASSIGN_OR_RETURN(s->structure_, BuildBlockSparseStructure(s->graph_));
  s->problem_.graph = &s->graph_;
  s->problem_.vertices.assign(key_vertices.begin(), key_vertices.end());
  s->problem_.normals.assign(key_normals.begin(), key_normals.end());
  if (!key_intensity.empty()) {
    if (key_intensity.size() != key_vertices.size())
      return InvalidArgumentError(fmt::format("NonRigidSolver: {} key intensities for {} key vertices: give one per vertex "
                                              "or none", key_intensity.size(), key_vertices.size()));
    for (size_t v = 0; v < key_intensity.size(); ++v)
      if (!(key_intensity[v] >= 0.0f && key_intensity[v] <= 1.0f))
        return InvalidArgumentError(fmt::format("NonRigidSolver: key intensity {} = {} is not a luminance in [0, 1]", v,
                                                key_intensity[v]));
    s->problem_.intensities.assign(key_intensity.begin(), key_intensity.end());
  }
  return s;
}

Status NonRigidSolver::CheckFrame(const fusion::DeviceViews* views, const Correspondences& correspondences,
                                  const NonRigidOptions& options, const fusion::WarpField& warp) const {
  HOLOCAP_RETURN_IF_ERROR(CheckWarp(warp, graph_.num_nodes()));
  const size_t nv = problem_.vertices.size();
  for (size_t c = 0; c < correspondences.size(); ++c) {
    const Correspondence& k = correspondences[c];
    if (k.vertex < 0 || k.vertex >= static_cast<int>(nv) || !k.target.allFinite() || !std::isfinite(k.confidence) ||
        k.confidence < 0)
      return InvalidArgumentError(fmt::format("AlignNonRigid: correspondences[{}] (vertex {}) must name a key vertex in "
                                              "[0, {}) with a finite target and a confidence >= 0", c, k.vertex, nv));
  }
  if (views == nullptr) return OkStatus();
  for (size_t i = 0; i < views->views.size(); ++i) {
    const fusion::ViewLevel& l = views->views[i].levels[options.data_level];
    const size_t n = static_cast<size_t>(std::max(0, l.width)) * std::max(0, l.height);
    if (l.width <= 0 || l.height <= 0 || l.vertex.count() < n || l.normal.count() < n || l.camera_buffer.count() < 1 ||
        l.camera.width != l.width || l.camera.height != l.height)
      return InvalidArgumentError(fmt::format("AlignNonRigid: view {} level {} is empty or incomplete; build the views "
                                              "with fusion::BuildViews", i, options.data_level));
  }
  return OkStatus();
}

Status NonRigidSolver::Solve(const fusion::DeviceViews& views, const Correspondences& correspondences,
                             const NonRigidOptions& options, fusion::WarpField* warp, SolveReport* report,
                             const DeviceHullFields* hull) {
  return Run(&views, nullptr, correspondences, options, warp, report, hull);
}

Status NonRigidSolver::BuildHullFields(const fusion::DeviceViews& views, const NonRigidOptions& options,
                                       DeviceHullFields* fields) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  return BuildDeviceHullFields(*registry_, views, options.data_level, options.hull_radius_px, fields);
}

Status NonRigidSolver::SolveFixedData(const std::vector<DataPair>& pairs, const Correspondences& correspondences,
                                      const NonRigidOptions& options, fusion::WarpField* warp, SolveReport* report) {
  const int nv = static_cast<int>(problem_.vertices.size());
  for (size_t i = 0; i < pairs.size(); ++i)
    if (pairs[i].vertex < 0 || pairs[i].vertex >= nv || !pairs[i].point.allFinite() || !pairs[i].normal.allFinite())
      return InvalidArgumentError(fmt::format("NonRigidSolver::SolveFixedData: pairs[{}] (vertex {}) must name a key "
                                              "vertex in [0, {}) with a finite point and normal", i, pairs[i].vertex, nv));
  return Run(nullptr, &pairs, correspondences, options, warp, report, nullptr);
}

Status NonRigidSolver::Run(const fusion::DeviceViews* views, const std::vector<DataPair>* pairs,
                           const Correspondences& correspondences, const NonRigidOptions& options,
                           fusion::WarpField* warp, SolveReport* report, const DeviceHullFields* hull) {
  const auto t0 = std::chrono::steady_clock::now();
  if (warp == nullptr || report == nullptr) return InvalidArgumentError("AlignNonRigid: warp and report must not be null");
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  *report = SolveReport{};
  if (views != nullptr && views->views.empty()) {
    NotRun(report, "no views");
    report->ms = MillisecondsSince(t0);
    return OkStatus();
  }
  HOLOCAP_RETURN_IF_ERROR(CheckFrame(views, correspondences, options, *warp));
  if (graph_.num_nodes() < 2) {
    NotRun(report, fmt::format("the deformation graph has {} node: a non-rigid solve needs at least 2 (a single node "
                               "is a rigid problem: use AlignRigid)", graph_.num_nodes()));
    report->ms = MillisecondsSince(t0);
    return OkStatus();
  }
  problem_.correspondences = correspondences;
  problem_.edge_weights = RegularizerEdgeWeights(graph_, structure_, *warp, options.reg_sigma_m);
  problem_.options = options;
  problem_.views.clear();
  problem_.hull.clear();
  const bool use_hull = options.hull_weight > 0 && views != nullptr;  // E_hull needs the views' silhouettes
  if (options.backend == NonRigidBackend::kHostCholmod) {
    if (views != nullptr) {
      HOLOCAP_ASSIGN_OR_RETURN(problem_.views, DownloadViews(registry_->context(), *views, options.data_level,
                                                             options.color_weight > 0, use_hull));
    }
    if (use_hull) problem_.hull = ComputeHullFields(problem_.views, options.hull_radius_px);
    HOLOCAP_RETURN_IF_ERROR(SolveNonRigidOnHost(problem_, structure_, pairs, warp, report));
  } else {
    if (device_ == nullptr) {
      HOLOCAP_ASSIGN_OR_RETURN(device_, NonRigidDevice::Create(*registry_, problem_, structure_));
    }
    if (use_hull && hull == nullptr) {
      HOLOCAP_RETURN_IF_ERROR(BuildHullFields(*views, options, &own_hull_));
      hull = &own_hull_;
    }
    HOLOCAP_RETURN_IF_ERROR(device_->Solve(problem_, views, pairs, warp, report, use_hull ? hull : nullptr));
  }
  report->ms = MillisecondsSince(t0);
  return OkStatus();
}

Result<std::vector<DataPair>> NonRigidSolver::Associate(const fusion::DeviceViews& views,
                                                        const NonRigidOptions& options, const fusion::WarpField& warp) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  HOLOCAP_RETURN_IF_ERROR(CheckFrame(&views, {}, options, warp));
  NonRigidProblem p;
  p.graph = &graph_;
  p.vertices = problem_.vertices;
  p.normals = problem_.normals;
  p.options = options;
  HOLOCAP_ASSIGN_OR_RETURN(p.views, DownloadViews(registry_->context(), views, options.data_level));
  return AssociateData(p, warp);
}

}  // namespace holocap::solver
