// Forward, backward and final matching around one NonRigidSolver (the persistent form of
// AlignNonRigid). See solver/non_rigid_matching.h.
#include "solver/non_rigid_matching.h"

#include <fmt/format.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/elapsed.h"
#include "core/se3.h"
#include "solver/align_non_rigid.h"
#include "solver/non_rigid_solver.h"
#include "solver/point_index.h"

namespace holocap::solver {
namespace {
bool FiniteLength(float v) { return std::isfinite(v) && v > 0.0f; }
bool Cosine(float v) { return v >= -1.0f && v <= 1.0f; }

Status CheckSurface(std::span<const Eigen::Vector3f> vertices, std::span<const Eigen::Vector3f> normals,
                    const fusion::DeformationGraph& graph, const fusion::WarpField* warp) {
  if (warp == nullptr) return InvalidArgumentError("warp must not be null");
  if (normals.size() != vertices.size() || graph.vertex_nodes.size() != vertices.size() ||
      graph.vertex_weights.size() != vertices.size())
    return InvalidArgumentError(fmt::format("key surface: {} vertices, {} normals, a graph skinning {} vertices; all must "
                                            "match", vertices.size(), normals.size(), graph.vertex_nodes.size()));
  if (warp->num_nodes() != graph.num_nodes() || warp->node_translations.size() != warp->node_rotations.size())
    return InvalidArgumentError(fmt::format("warp: {} nodes, the graph has {}", warp->num_nodes(), graph.num_nodes()));
  return OkStatus();
}

// The key vertices and normals blended by the node transforms, before the global rigid part.
void BlendKeySurface(std::span<const Eigen::Vector3f> vertices, std::span<const Eigen::Vector3f> normals,
                     const fusion::DeformationGraph& graph, const fusion::WarpField& warp,
                     std::vector<Eigen::Vector3f>* blended, std::vector<Eigen::Vector3f>* blended_normals) {
  fusion::WarpField local = warp;
  local.global = Transform::Identity();
  blended->resize(vertices.size());
  blended_normals->resize(vertices.size());
  for (size_t v = 0; v < vertices.size(); ++v) {
    (*blended)[v] = fusion::WarpPoint(graph, local, graph.vertex_nodes[v], graph.vertex_weights[v], vertices[v]);
    (*blended_normals)[v] = fusion::WarpNormal(local, graph.vertex_nodes[v], graph.vertex_weights[v], normals[v]);
  }
}

void AddIterations(const SolveReport& r, MatchingReport* report) { report->iterations += r.iterations; }

// The damping of the next one-iteration call of a re-associating pass (forward with a refreshed
// source, backward). After an accepted step the warp and so the pairs are new: a new energy, started
// from initial_mu (what these passes always did). After a rejected step nothing changed, so the call
// continues the LM run from the damping the rejection left; restarting at initial_mu would repeat
// the same rejected step on every later call and the pass would never move.
double NextCallMu(const SolveReport& r, double initial_mu) {
  const bool rejected = !r.per_iteration.empty() && !r.per_iteration.back().accepted;
  return rejected && r.next_mu > 0 ? r.next_mu : initial_mu;
}

Status CheckSchedule(const MatchingSchedule& schedule, const char* field) {
  if (schedule.forward < 0 || schedule.backward < 0 || schedule.final < 0 || schedule.pairs < 0 ||
      schedule.forward > 1000 || schedule.backward > 1000 || schedule.final > 1000 || schedule.pairs > 1000)
    return InvalidArgumentError(fmt::format("MatchingOptions.{} = {{forward {}, backward {}, final {}, pairs {}}}: each "
                                            "must be in [0, 1000]", field, schedule.forward, schedule.backward,
                                            schedule.final, schedule.pairs));
  if (schedule.forward + schedule.final == 0)
    return InvalidArgumentError(
        fmt::format("MatchingOptions.{}: forward and final are both 0, so nothing would be solved", field));
  return OkStatus();
}

}  // namespace

Status MatchingOptions::Validate() const {
  HOLOCAP_RETURN_IF_ERROR(CheckSchedule(schedule, "schedule"));
  if (recovery_min_fit > 0) HOLOCAP_RETURN_IF_ERROR(CheckSchedule(recovery_schedule, "recovery_schedule"));
  HOLOCAP_RETURN_IF_ERROR(solve.Validate());
  if (data_stride_px < 1 || data_stride_px > 64)
    return InvalidArgumentError(fmt::format("MatchingOptions.data_stride_px = {}: must be in [1, 64]", data_stride_px));
  if (rigid_iterations < 0 || rigid_iterations > 1000)
    return InvalidArgumentError(fmt::format("MatchingOptions.rigid_iterations = {}: must be in [0, 1000]", rigid_iterations));
  if (!FiniteLength(rigid_gate_start_m) || !FiniteLength(rigid_gate_end_m))
    return InvalidArgumentError("MatchingOptions.rigid_gate_start_m and rigid_gate_end_m must be positive lengths in metres");
  if (!Cosine(rigid_normal_gate) || !Cosine(backward_normal_gate))
    return InvalidArgumentError("MatchingOptions.rigid_normal_gate and backward_normal_gate are cosines in [-1, 1]");
  if (rigid_min_inliers < 6)
    return InvalidArgumentError(fmt::format("MatchingOptions.rigid_min_inliers = {}: must be >= 6", rigid_min_inliers));
  if (rigid_vertex_stride < 1)
    return InvalidArgumentError(fmt::format("MatchingOptions.rigid_vertex_stride = {}: must be >= 1", rigid_vertex_stride));
  if (!FiniteLength(backward_distance_gate_m))
    return InvalidArgumentError("MatchingOptions.backward_distance_gate_m must be a positive length in metres");
  if (!FiniteLength(fit_gate_m))
    return InvalidArgumentError("MatchingOptions.fit_gate_m must be a positive length in metres");
  if (!FiniteLength(fit_distance_gate_m))
    return InvalidArgumentError("MatchingOptions.fit_distance_gate_m must be a positive length in metres");
  if (!(recovery_min_fit >= 0 && recovery_min_fit <= 1))
    return InvalidArgumentError(fmt::format("MatchingOptions.recovery_min_fit = {}: a fraction in [0, 1] (0 disables)",
                                            recovery_min_fit));
  if (!(recovery_margin >= 0 && recovery_margin < 1))
    return InvalidArgumentError(fmt::format("MatchingOptions.recovery_margin = {}: a fraction in [0, 1)", recovery_margin));
  if (!(recovery_reg_weight >= 0) || !std::isfinite(recovery_reg_weight))
    return InvalidArgumentError(fmt::format(
        "MatchingOptions.recovery_reg_weight = {}: must be finite and >= 0 (0: solve.reg_weight)", recovery_reg_weight));
  if (!(recovery_corr_tau_m >= 0) || !std::isfinite(recovery_corr_tau_m))
    return InvalidArgumentError(fmt::format(
        "MatchingOptions.recovery_corr_tau_m = {}: must be finite and >= 0 (0: solve.corr_tau_m)", recovery_corr_tau_m));
  if (!(recovery_source_weight >= 0) || !std::isfinite(recovery_source_weight))
    return InvalidArgumentError(fmt::format("MatchingOptions.recovery_source_weight = {}: must be finite and >= 0",
                                            recovery_source_weight));
  if (!(forward_confidence >= 0) || !(backward_confidence >= 0) || !std::isfinite(forward_confidence) ||
      !std::isfinite(backward_confidence))
    return InvalidArgumentError("MatchingOptions.forward_confidence and backward_confidence must be finite and >= 0");
  if (!(source_weight >= 0) || !std::isfinite(source_weight))
    return InvalidArgumentError(
        fmt::format("MatchingOptions.source_weight = {}: must be finite and >= 0", source_weight));
  if (!(backward_data_weight >= 0) || !std::isfinite(backward_data_weight))
    return InvalidArgumentError("MatchingOptions.backward_data_weight must be finite and >= 0");
  return OkStatus();
}

Status PreAlignRigid(std::span<const Eigen::Vector3f> key_vertices, std::span<const Eigen::Vector3f> key_normals,
                     const fusion::DeformationGraph& graph, const DataCloud& data, const PointIndex& data_index,
                     const MatchingOptions& options, fusion::WarpField* warp, RigidPreAlignReport* report) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  HOLOCAP_RETURN_IF_ERROR(CheckSurface(key_vertices, key_normals, graph, warp));
  if (report == nullptr) return InvalidArgumentError("PreAlignRigid: report must not be null");
  *report = {};
  if (options.rigid_iterations == 0) {
    report->message = "rigid_iterations is 0";
    return OkStatus();
  }
  std::vector<Eigen::Vector3f> blended, blended_n;
  BlendKeySurface(key_vertices, key_normals, graph, *warp, &blended, &blended_n);
  Transform global = warp->global;
  const int n_it = options.rigid_iterations;
  for (int it = 0; it < n_it; ++it) {
    const double f = n_it == 1 ? 1.0 : static_cast<double>(it) / (n_it - 1);
    const float gate = static_cast<float>(options.rigid_gate_start_m *
                                          std::pow(options.rigid_gate_end_m / options.rigid_gate_start_m, f));
    const Eigen::Matrix3f rotation = global.linear().cast<float>();
    const Eigen::Vector3f translation = global.translation().cast<float>();
    // Pairs (p, q, n_q) of this iteration.
    std::vector<Eigen::Vector3d> ps, qs, ns;
    for (size_t v = 0; v < blended.size(); v += options.rigid_vertex_stride) {
      const Eigen::Vector3f p = rotation * blended[v] + translation;
      const Eigen::Vector3f n = rotation * blended_n[v];
      if (!p.allFinite() || !n.allFinite()) continue;
      const PointIndex::Neighbour nb = data_index.Nearest(p, gate);
      if (nb.index < 0 || !(n.dot(data.normals[nb.index]) > options.rigid_normal_gate)) continue;
      ps.push_back(p.cast<double>());
      qs.push_back(data.points[nb.index].cast<double>());
      ns.push_back(data.normals[nb.index].cast<double>());
    }
    const int count = static_cast<int>(ps.size());
    if (count < options.rigid_min_inliers) {
      report->message = fmt::format("iteration {}: {} inliers within {:.3f} m (< rigid_min_inliers {})", it, count, gate,
                                    options.rigid_min_inliers);
      break;
    }
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& p : ps) centre += p;
    centre /= count;
    double radius_sq = 0;
    for (const Eigen::Vector3d& p : ps) radius_sq += (p - centre).squaredNorm();
    const double radius = std::max(std::sqrt(radius_sq / count), 1e-3);
    // r = n_qᵀ(p − q) after p ← c + exp([ω]×)(p − c) + t, linearised: J = [((p − c) × n_q)ᵀ, n_qᵀ].
    Eigen::Matrix<double, 6, 6> jtj = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> jtr = Eigen::Matrix<double, 6, 1>::Zero();
    double sq = 0;
    for (int i = 0; i < count; ++i) {
      Eigen::Matrix<double, 6, 1> j;
      j.head<3>() = (ps[i] - centre).cross(ns[i]);
      j.tail<3>() = ns[i];
      const double r = ns[i].dot(ps[i] - qs[i]);
      jtj += j * j.transpose();
      jtr += j * r;
      sq += r * r;
    }
    report->iterations = it + 1;
    report->inliers = count;
    report->rms_m = std::sqrt(sq / count);
    // Conditioning with rotation in units of the point spread (unit-free ratio).
    Eigen::Matrix<double, 6, 1> scale;
    scale << radius, radius, radius, 1, 1, 1;
    const Eigen::Matrix<double, 6, 6> scaled = scale.asDiagonal().inverse() * jtj * scale.asDiagonal().inverse();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig(scaled);
    if (!(eig.eigenvalues()(0) > 1e-6 * eig.eigenvalues()(5))) {
      report->message = fmt::format("iteration {}: ill-conditioned (eigenvalue ratio {:.3g})", it,
                                    eig.eigenvalues()(0) / eig.eigenvalues()(5));
      break;
    }
    const Eigen::Matrix<double, 6, 1> x = jtj.ldlt().solve(-jtr);
    if (!x.allFinite()) {
      report->message = fmt::format("iteration {}: non-finite step", it);
      break;
    }
    Transform increment = Transform::Identity();
    increment.linear() = So3Exp(x.head<3>());
    increment.translation() = centre + x.tail<3>() - increment.linear() * centre;
    global = increment * global;
    report->applied = true;
    if (x.head<3>().norm() < 1e-7 && x.tail<3>().norm() < 1e-7) break;
  }
  if (report->applied) warp->global = global;
  return OkStatus();
}

Correspondences ForwardCorrespondences(const NonRigidProblem& problem, const fusion::WarpField& warp,
                                       float confidence) {
  std::vector<Eigen::Vector3f> warped, warped_n;
  WarpKeySurface(problem, warp, &warped, &warped_n);
  const std::vector<DataPair> pairs = AssociateData(problem, warp);
  // Of each vertex's views, the data point nearest to ṽ.
  std::vector<int> best(warped.size(), -1);
  std::vector<double> best_d(warped.size(), 0);
  for (int i = 0; i < static_cast<int>(pairs.size()); ++i) {
    const int v = pairs[i].vertex;
    const double d = (pairs[i].point - warped[v].cast<double>()).squaredNorm();
    if (best[v] < 0 || d < best_d[v]) best[v] = i, best_d[v] = d;
  }
  Correspondences out;
  for (size_t v = 0; v < warped.size(); ++v) {
    if (best[v] < 0) continue;
    const DataPair& pair = pairs[best[v]];
    const Eigen::Vector3d wv = warped[v].cast<double>();
    const Eigen::Vector3d foot = wv + pair.normal * pair.normal.dot(pair.point - wv);
    out.push_back({static_cast<int32_t>(v), foot.cast<float>(), confidence});
  }
  return out;
}

namespace {
// Per data point, its closest warped key vertex within `gate_m` that faces the same way
// (n_q·ñ_r > normal_gate), or −1.
std::vector<int32_t> NearestFacingVertex(const std::vector<Eigen::Vector3f>& warped,
                                         const std::vector<Eigen::Vector3f>& warped_n, const DataCloud& data,
                                         float gate_m, float normal_gate) {
  const PointIndex index(warped);
  std::vector<int32_t> vertex(data.points.size(), -1);
  for (int i = 0; i < data.size(); ++i) {
    const PointIndex::Neighbour nb = index.Nearest(data.points[i], gate_m);
    if (nb.index >= 0 && data.normals[i].dot(warped_n[nb.index]) > normal_gate) vertex[i] = nb.index;
  }
  return vertex;
}
}  // namespace

BackwardMatches MatchBackward(const NonRigidProblem& problem, const fusion::WarpField& warp, const DataCloud& data,
                              const MatchingOptions& options) {
  std::vector<Eigen::Vector3f> warped, warped_n;
  WarpKeySurface(problem, warp, &warped, &warped_n);
  BackwardMatches m;
  m.vertex = NearestFacingVertex(warped, warped_n, data, options.backward_distance_gate_m, options.backward_normal_gate);
  m.matched = static_cast<int>(std::count_if(m.vertex.begin(), m.vertex.end(), [](int32_t v) { return v >= 0; }));
  return m;
}

double DataFit(const NonRigidProblem& problem, const fusion::WarpField& warp, const DataCloud& data,
               const MatchingOptions& options) {
  if (data.size() == 0) return 0;
  std::vector<Eigen::Vector3f> warped, warped_n;
  WarpKeySurface(problem, warp, &warped, &warped_n);
  const std::vector<int32_t> vertex =
      NearestFacingVertex(warped, warped_n, data, options.fit_distance_gate_m, options.backward_normal_gate);
  int explained = 0;
  for (int i = 0; i < data.size(); ++i) {
    const int32_t v = vertex[i];
    if (v >= 0 && std::abs(warped_n[v].dot(data.points[i] - warped[v])) <= options.fit_gate_m) ++explained;
  }
  return static_cast<double>(explained) / data.size();
}

void ScaleConfidence(float scale, Correspondences* pairs) {
  if (scale == 1.0f) return;
  for (Correspondence& c : *pairs) c.confidence *= scale;
}

Correspondences ReverseBackwardMatches(const BackwardMatches& matches, const DataCloud& data, float confidence) {
  int num_vertices = 0;
  for (int32_t v : matches.vertex) num_vertices = std::max(num_vertices, v + 1);
  std::vector<Eigen::Vector3d> sum(num_vertices, Eigen::Vector3d::Zero());
  std::vector<int> count(num_vertices, 0);
  for (size_t i = 0; i < matches.vertex.size() && i < data.points.size(); ++i) {
    const int32_t v = matches.vertex[i];
    if (v < 0) continue;
    sum[v] += data.points[i].cast<double>();
    ++count[v];
  }
  Correspondences out;
  for (int v = 0; v < num_vertices; ++v)
    if (count[v] > 0) out.push_back({v, (sum[v] / count[v]).cast<float>(), confidence});
  return out;
}

Correspondences ReverseBackwardMatchesToPlane(const NonRigidProblem& problem, const fusion::WarpField& warp,
                                              const BackwardMatches& matches, const DataCloud& data, float confidence) {
  std::vector<Eigen::Vector3f> warped, warped_n;
  WarpKeySurface(problem, warp, &warped, &warped_n);
  std::vector<double> sum(warped.size(), 0.0);
  std::vector<int> count(warped.size(), 0);
  for (size_t i = 0; i < matches.vertex.size() && i < data.points.size(); ++i) {
    const int32_t v = matches.vertex[i];
    if (v < 0 || v >= static_cast<int32_t>(warped.size())) continue;
    sum[v] += warped_n[v].cast<double>().dot((data.points[i] - warped[v]).cast<double>());
    ++count[v];
  }
  Correspondences out;
  for (size_t v = 0; v < warped.size(); ++v)
    if (count[v] > 0)
      out.push_back({static_cast<int32_t>(v), warped[v] + static_cast<float>(sum[v] / count[v]) * warped_n[v], confidence});
  return out;
}

Status TrackNonRigid(cl::ProgramRegistry& registry, std::span<const Eigen::Vector3f> key_vertices,
                     std::span<const Eigen::Vector3f> key_normals, const fusion::DeformationGraph& graph,
                     const fusion::DeviceViews& views, const CorrespondenceSource* source,
                     const MatchingOptions& options, fusion::WarpField* warp, MatchingReport* report,
                     std::unique_ptr<NonRigidSolver>* solver_cache, const CorrespondenceSource* recovery_source,
                     std::span<const float> key_intensity) {
  const auto t0 = std::chrono::steady_clock::now();
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (report == nullptr) return InvalidArgumentError("TrackNonRigid: report must not be null");
  HOLOCAP_RETURN_IF_ERROR(CheckSurface(key_vertices, key_normals, graph, warp));
  *report = {};
  auto finish = [&](std::string failure) {
    report->failure = std::move(failure);
    report->ms = MillisecondsSince(t0);
    return OkStatus();
  };
  if (key_vertices.empty() || graph.num_nodes() == 0) return finish("empty key surface or graph");
  if (views.views.empty()) return finish("no views");

  // 0. Data.
  NonRigidProblem problem;
  problem.graph = &graph;
  problem.vertices.assign(key_vertices.begin(), key_vertices.end());
  problem.normals.assign(key_normals.begin(), key_normals.end());
  problem.options = options.solve;
  HOLOCAP_ASSIGN_OR_RETURN(problem.views, DownloadViews(registry.context(), views, options.solve.data_level));
  const DataCloud data = ExtractDataCloud(problem.views, options.data_stride_px);
  report->data_points = data.size();
  if (data.size() == 0) return finish("no valid data pixel in any view (no foreground, or all depth invalid)");
  const PointIndex data_index(data.points);

  // Every pass below solves on one NonRigidSolver: the key surface, skinning, graph and block
  // structure are built and uploaded once per call instead of once per pass (4 times per frame
  // with the default schedule).
  std::unique_ptr<NonRigidSolver> local_solver;
  std::unique_ptr<NonRigidSolver>& solver = solver_cache != nullptr ? *solver_cache : local_solver;
  if (solver != nullptr && (solver->problem().vertices.size() != key_vertices.size() ||
                            solver->graph().num_nodes() != graph.num_nodes()))
    solver.reset();  // made for another key surface
  // E_hull's images, built by the first solve that uses the term and shared by the frame's others
  // (every pass's options derive from options.solve: the same data level and filter radius).
  DeviceHullFields hull_fields;
  bool hull_built = false;
  auto align = [&](const Correspondences& pairs, const NonRigidOptions& o, fusion::WarpField* w,
                   SolveReport* r) -> Status {
    const auto ts = std::chrono::steady_clock::now();
    HOLOCAP_RETURN_IF_ERROR(o.Validate());
    *r = SolveReport{};
    if (solver == nullptr) {
      HOLOCAP_ASSIGN_OR_RETURN(solver, NonRigidSolver::Create(registry, key_vertices, key_normals, graph, key_intensity));
    }
    const DeviceHullFields* hull = nullptr;
    if (o.hull_weight > 0 && o.backend == NonRigidBackend::kDevicePcg) {
      if (!hull_built) HOLOCAP_RETURN_IF_ERROR(solver->BuildHullFields(views, o, &hull_fields));
      hull_built = true;
      hull = &hull_fields;
    }
    HOLOCAP_RETURN_IF_ERROR(solver->Solve(views, pairs, o, w, r, hull));
    r->ms = MillisecondsSince(ts);
    return OkStatus();
  };

  // 1. Rigid pre-alignment.
  HOLOCAP_RETURN_IF_ERROR(
      PreAlignRigid(key_vertices, key_normals, graph, data, data_index, options, warp, &report->rigid));

  // 2. Source pairs at the pre-aligned warp (unscaled: each run below weighs them).
  Correspondences source_pairs;
  if (source != nullptr) {
    const CorrespondenceQuery query{key_vertices, key_normals, &graph, warp, &data, &data_index, &registry};
    HOLOCAP_RETURN_IF_ERROR(source->Find(query, &source_pairs));
  }
  report->source_pairs = static_cast<int>(source_pairs.size());
  const fusion::WarpField pre_aligned = *warp;

  // Steps 3–5 from *w with one schedule and source weight; the passes' fields of *rep, and the
  // failure (empty on success) in *failure.
  // `src` null: the pairs queried at step 2; otherwise that source, queried at *w first.
  auto run_passes = [&](const MatchingSchedule& schedule, float source_weight, bool refresh_source,
                        const CorrespondenceSource* src, const NonRigidOptions& solve, fusion::WarpField* w,
                        MatchingReport* rep, std::string* failure) -> Status {
    Correspondences weighted = source_pairs;
    if (src != nullptr) {
      const CorrespondenceQuery query{key_vertices, key_normals, &graph, w, &data, &data_index, &registry};
      HOLOCAP_RETURN_IF_ERROR(src->Find(query, &weighted));
    } else {
      src = source;
    }
    ScaleConfidence(source_weight, &weighted);
    // 2b. The pairs and ARAP alone. Not fatal: a failed solve leaves *w where it was.
    if (schedule.pairs > 0 && !weighted.empty()) {
      NonRigidOptions o = solve;
      o.data_weight = 0;
      o.hull_weight = 0;
      o.color_weight = 0;
      o.max_iterations = schedule.pairs;
      HOLOCAP_RETURN_IF_ERROR(align(weighted, o, w, &rep->pairs));
      AddIterations(rep->pairs, rep);
    }
    // 3. Forward.
    if (schedule.forward > 0) {
      NonRigidOptions o = solve;
      const bool refresh = src != nullptr && refresh_source && schedule.forward > 1;
      o.max_iterations = refresh ? 1 : schedule.forward;
      const int calls = refresh ? schedule.forward : 1;
      for (int call = 0; call < calls; ++call) {
        if (call > 0) {
          const CorrespondenceQuery query{key_vertices, key_normals, &graph, w, &data, &data_index, &registry};
          HOLOCAP_RETURN_IF_ERROR(src->Find(query, &weighted));
          ScaleConfidence(source_weight, &weighted);
        }
        SolveReport r;
        HOLOCAP_RETURN_IF_ERROR(align(weighted, o, w, &r));
        o.initial_mu = NextCallMu(r, solve.initial_mu);
        // One report for the pass: the first call's start, the last call's end, every iteration.
        if (call == 0) {
          rep->forward = r;
        } else {
          rep->forward.per_iteration.insert(rep->forward.per_iteration.end(), r.per_iteration.begin(),
                                            r.per_iteration.end());
          rep->forward.iterations += r.iterations;
          rep->forward.final = r.final;
          rep->forward.termination = r.termination;
          rep->forward.converged = r.converged;
          rep->forward.failure = r.failure;
          rep->forward.ms += r.ms;
        }
        if (!r.failure.empty()) break;
      }
      AddIterations(rep->forward, rep);
      rep->converged = rep->forward.converged;
      if (!rep->forward.failure.empty()) {
        *failure = "forward: " + rep->forward.failure;
        return OkStatus();
      }
    }
    if (schedule.final == 0) return OkStatus();
    const Correspondences forward_pairs = ForwardCorrespondences(problem, *w, options.forward_confidence);
    rep->forward_pairs = static_cast<int>(forward_pairs.size());

    // 4. Backward, on a copy of the forward warp.
    Correspondences reversed;
    if (schedule.backward > 0) {
      fusion::WarpField backward_warp = *w;
      NonRigidOptions o = solve;
      o.max_iterations = 1;
      o.data_weight = options.backward_data_weight;
      // Without a data term every vertex would count as unobserved; E_hull only joins with it.
      if (!(o.data_weight > 0)) o.hull_weight = 0;
      for (int it = 0; it < schedule.backward; ++it) {
        const BackwardMatches m = MatchBackward(problem, backward_warp, data, options);
        const Correspondences pairs =
            options.backward_point_to_plane
                ? ReverseBackwardMatchesToPlane(problem, backward_warp, m, data, options.backward_confidence)
                : ReverseBackwardMatches(m, data, options.backward_confidence);
        SolveReport r;
        HOLOCAP_RETURN_IF_ERROR(align(pairs, o, &backward_warp, &r));
        o.initial_mu = NextCallMu(r, solve.initial_mu);
        AddIterations(r, rep);
        const bool failed = !r.failure.empty();
        rep->backward.push_back(std::move(r));
        if (failed) break;  // not fatal: C_b from the last good backward warp
      }
      const BackwardMatches m = MatchBackward(problem, backward_warp, data, options);
      rep->backward_pairs = m.matched;
      reversed = options.backward_point_to_plane
                     ? ReverseBackwardMatchesToPlane(problem, backward_warp, m, data, options.backward_confidence)
                     : ReverseBackwardMatches(m, data, options.backward_confidence);
      rep->backward_vertices = static_cast<int>(reversed.size());
    }

    // 5. Final, from the forward warp.
    Correspondences final_pairs = forward_pairs;
    final_pairs.insert(final_pairs.end(), reversed.begin(), reversed.end());
    NonRigidOptions o = solve;
    o.max_iterations = schedule.final;
    HOLOCAP_RETURN_IF_ERROR(align(final_pairs, o, w, &rep->final));
    AddIterations(rep->final, rep);
    rep->converged = rep->final.converged;
    if (!rep->final.failure.empty()) *failure = "final: " + rep->final.failure;
    return OkStatus();
  };

  std::string failure;
  HOLOCAP_RETURN_IF_ERROR(run_passes(options.schedule, options.source_weight, options.refresh_source, nullptr,
                                     options.solve, warp, report, &failure));
  if (!failure.empty()) return finish(failure);
  report->data_fit = DataFit(problem, *warp, data, options);

  // 6. Recovery: a poor fit is solved again (from the pre-aligned warp, or from the result with
  // recovery_continue) with the recovery schedule, source weight and, when given, recovery_source;
  // a result that explains more data (by more than recovery_margin) than the best so far is kept.
  // With recovery_schedule.pairs > 0 the retry runs twice, without and then with the pairs-first
  // iterations (step 2b): on noisy learned pairs the correspondence-first solve sometimes drags a
  // part the data held (the head, a shin) into a wrong basin, and the fit tells the two apart
  // (docs/benchmarks.md, "#5 on real RGB-D").
  if (options.recovery_min_fit > 0 && report->data_fit < options.recovery_min_fit) {
    const auto tr = std::chrono::steady_clock::now();
    const fusion::WarpField retry_start = options.recovery_continue ? *warp : pre_aligned;
    NonRigidOptions retry_solve = options.solve;
    if (options.recovery_reg_weight > 0) retry_solve.reg_weight = options.recovery_reg_weight;
    if (options.recovery_corr_tau_m > 0) retry_solve.corr_tau_m = options.recovery_corr_tau_m;
    double best_fit = report->data_fit, best_tried = -1;
    const int variants = options.recovery_schedule.pairs > 0 ? 2 : 1;
    for (int variant = 0; variant < variants; ++variant) {
      MatchingSchedule schedule = options.recovery_schedule;
      if (variant == 0) schedule.pairs = 0;
      fusion::WarpField retry_warp = retry_start;
      MatchingReport retry;
      std::string retry_failure;
      HOLOCAP_RETURN_IF_ERROR(run_passes(schedule, options.recovery_source_weight, options.recovery_refresh_source,
                                         recovery_source, retry_solve, &retry_warp, &retry, &retry_failure));
      report->recovery_tried = true;
      report->iterations += retry.iterations;
      if (!retry_failure.empty()) continue;
      const double fit = DataFit(problem, retry_warp, data, options);
      best_tried = std::max(best_tried, fit);
      if (fit > best_fit + options.recovery_margin) {
        best_fit = fit;
        report->recovered = true;
        report->recovery_pairs_first = schedule.pairs > 0;
        report->recovery_fit = fit;
        report->pairs = std::move(retry.pairs);
        report->forward = std::move(retry.forward);
        report->forward_pairs = retry.forward_pairs;
        report->backward = std::move(retry.backward);
        report->backward_pairs = retry.backward_pairs;
        report->backward_vertices = retry.backward_vertices;
        report->final = std::move(retry.final);
        report->converged = retry.converged;
        *warp = retry_warp;
      }
    }
    if (!report->recovered) report->recovery_fit = best_tried;
    report->recovery_ms = MillisecondsSince(tr);
  }
  return finish("");
}

std::vector<float> KeyLuminance(std::span<const Rgb8> colors) {
  std::vector<float> out(colors.size());
  for (size_t i = 0; i < colors.size(); ++i) {
    const Rgb8& c = colors[i];
    const float r = static_cast<float>(c.r), g = static_cast<float>(c.g), b = static_cast<float>(c.b);
    out[i] = (0.299f * r + 0.587f * g + 0.114f * b) * (1.0f / 255.0f);
  }
  return out;
}

}  // namespace holocap::solver
