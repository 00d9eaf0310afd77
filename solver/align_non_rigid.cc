// AlignNonRigid: input checks, the host LM loop, and dispatch to the device loop.
// See solver/align_non_rigid.h.
#include "solver/align_non_rigid.h"

#include <fmt/format.h>

#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/elapsed.h"
#include "solver/non_rigid_device.h"
#include "solver/non_rigid_solver.h"
#include "solver/sparse_cholesky.h"

namespace holocap::solver {
namespace {
// The CHOLMOD matrix H + μD: the upper triangle of the 6N × 6N matrix, with, per block entry, its
// position in the value array (so refilling values costs no search).
struct UpperMatrix {
  Eigen::SparseMatrix<double> matrix;
  std::vector<int> position;  // per block, 36 entries (row-major); −1 below the diagonal of a diagonal block

  static UpperMatrix Build(const BlockSparseStructure& s) {
    UpperMatrix u;
    const int n = 6 * s.num_nodes;
    std::vector<Eigen::Triplet<double>> triplets;
    for (int b = 0; b < s.num_blocks(); ++b)
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j) {
          const int r = 6 * s.block_row[b] + i, c = 6 * s.block_col[b] + j;
          if (r <= c) triplets.emplace_back(r, c, 1.0);
        }
    u.matrix.resize(n, n);
    u.matrix.setFromTriplets(triplets.begin(), triplets.end());
    u.matrix.makeCompressed();
    u.position.assign(36 * s.num_blocks(), -1);
    const int* outer = u.matrix.outerIndexPtr();
    const int* inner = u.matrix.innerIndexPtr();
    for (int b = 0; b < s.num_blocks(); ++b)
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j) {
          const int r = 6 * s.block_row[b] + i, c = 6 * s.block_col[b] + j;
          if (r > c) continue;
          const int* pos = std::lower_bound(inner + outer[c], inner + outer[c + 1], r);
          u.position[36 * b + 6 * i + j] = static_cast<int>(pos - inner);
        }
    return u;
  }
  void Fill(const BlockSparseStructure& s, const std::vector<Matrix6d>& jtj, const Vector6d& damping) {
    double* values = matrix.valuePtr();
    for (int b = 0; b < s.num_blocks(); ++b)
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j) {
          const int p = position[36 * b + 6 * i + j];
          if (p < 0) continue;
          values[p] = jtj[b](i, j) + (b < s.num_nodes && i == j ? damping(i) : 0.0);
        }
  }
};

// D of §6: per parameter slot, the mean of the diagonal over all nodes; a slot that is zero
// everywhere (no term constrains it) gets a tiny positive floor so H + μD stays definite.
Vector6d MeanDiagonal(const BlockSparseStructure& s, const std::vector<Matrix6d>& jtj) {
  Vector6d d = Vector6d::Zero();
  for (int k = 0; k < s.num_nodes; ++k) d += jtj[k].diagonal();
  d /= std::max(1, s.num_nodes);
  const double floor = std::max(1e-12 * d.maxCoeff(), 1e-20);
  return d.cwiseMax(floor);
}

void Fail(SolveReport* report, SolveTermination termination, std::string why) {
  report->converged = false;
  report->termination = termination;
  report->failure = std::move(why);
}

}  // namespace

const char* ToString(SolveTermination t) {
  switch (t) {
    case SolveTermination::kNotRun: return "not run";
    case SolveTermination::kConverged: return "converged";
    case SolveTermination::kNoProgress: return "no progress";
    case SolveTermination::kMaxIterations: return "max iterations";
    case SolveTermination::kFailed: return "failed";
  }
  return "?";
}

Status NonRigidOptions::Validate() const {
  auto nonneg = [](float v) { return std::isfinite(v) && v >= 0.0f; };
  auto positive = [](float v) { return std::isfinite(v) && v > 0.0f; };
  if (!nonneg(data_weight) || !nonneg(corr_weight) || !nonneg(reg_weight))
    return InvalidArgumentError(fmt::format("NonRigidOptions: data_weight ({}), corr_weight ({}) and reg_weight ({}) must "
                                            "be finite and >= 0", data_weight, corr_weight, reg_weight));
  if (!nonneg(hull_weight))
    return InvalidArgumentError(fmt::format("NonRigidOptions.hull_weight = {}: must be finite and >= 0 (0 turns E_hull off)",
                                            hull_weight));
  if (hull_radius_px < 1 || hull_radius_px > 7)
    return InvalidArgumentError(fmt::format("NonRigidOptions.hull_radius_px = {}: must be in [1, 7] (the box filter's "
                                            "integer sums must stay exact in float)", hull_radius_px));
  if (!positive(hull_step_m) || !nonneg(hull_carve_margin_m) || !positive(hull_carve_ramp_m))
    return InvalidArgumentError(fmt::format("NonRigidOptions: hull_step_m ({}) and hull_carve_ramp_m ({}) must be > 0 and "
                                            "hull_carve_margin_m ({}) >= 0, in metres", hull_step_m, hull_carve_ramp_m,
                                            hull_carve_margin_m));
  if (!nonneg(color_weight) || !positive(color_tau))
    return InvalidArgumentError(fmt::format("NonRigidOptions: color_weight ({}) must be finite and >= 0 (0 turns E_color "
                                            "off) and color_tau ({}) > 0, in luminance", color_weight, color_tau));
  if (!positive(corr_tau_m) || !positive(reg_tau_m) || !positive(reg_sigma_m))
    return InvalidArgumentError("NonRigidOptions.corr_tau_m, reg_tau_m and reg_sigma_m must be positive lengths in metres");
  if (data_level < 0 || data_level >= fusion::kPyramidLevels)
    return InvalidArgumentError(fmt::format("NonRigidOptions.data_level = {}: must be in [0, {})", data_level,
                                            fusion::kPyramidLevels));
  if (!nonneg(min_camera_depth_m) || !nonneg(visibility_slack_m) || visibility_slack_m > 1.0f ||
      !positive(distance_gate_m))
    return InvalidArgumentError("NonRigidOptions: min_camera_depth_m and visibility_slack_m (<= 1 m) must be >= 0 and "
                                "distance_gate_m > 0, in metres");
  if (!(normal_gate >= -1.0f && normal_gate <= 1.0f))
    return InvalidArgumentError(fmt::format("NonRigidOptions.normal_gate = {}: a cosine in [-1, 1]", normal_gate));
  if (zbuffer_splat_radius_px < 0 || zbuffer_splat_radius_px > 4)
    return InvalidArgumentError(fmt::format("NonRigidOptions.zbuffer_splat_radius_px = {}: must be in [0, 4]",
                                            zbuffer_splat_radius_px));
  if (max_iterations < 0 || max_iterations > 1000)
    return InvalidArgumentError(fmt::format("NonRigidOptions.max_iterations = {}: must be in [0, 1000]", max_iterations));
  if (!(initial_mu > 0) || !std::isfinite(initial_mu))
    return InvalidArgumentError("NonRigidOptions.initial_mu must be positive");
  if (!(relative_decrease_tol >= 0 && relative_decrease_tol < 1))
    return InvalidArgumentError("NonRigidOptions.relative_decrease_tol must be in [0, 1)");
  if (max_consecutive_rejections < 1 || max_consecutive_rejections > 60)
    return InvalidArgumentError("NonRigidOptions.max_consecutive_rejections must be in [1, 60]");
  if (pcg_iterations < 1 || pcg_iterations > 1000)
    return InvalidArgumentError(fmt::format("NonRigidOptions.pcg_iterations = {}: must be in [1, 1000]", pcg_iterations));
  if (pcg_fused_max_nodes < 0)
    return InvalidArgumentError(
        fmt::format("NonRigidOptions.pcg_fused_max_nodes = {}: must be >= 0 (0: never fuse)", pcg_fused_max_nodes));
  if (assemble_group < 0 || assemble_group > 256 || (assemble_group & (assemble_group - 1)) != 0)
    return InvalidArgumentError(fmt::format(
        "NonRigidOptions.assemble_group = {}: must be a power of two in [1, 256], or 0 to choose by device type",
        assemble_group));
  return OkStatus();
}

Result<std::vector<HostView>> DownloadViews(const cl::Context& ctx, const fusion::DeviceViews& views, int level,
                                            bool with_color, bool with_silhouette) {
  std::vector<HostView> out;
  for (const fusion::DeviceView& view : views.views) {
    const fusion::ViewLevel& l = view.levels[level];
    HostView hv;
    hv.camera = l.camera;
    hv.world_T_depth = view.world_T_depth;
    HOLOCAP_ASSIGN_OR_RETURN(hv.vertex, l.vertex.Download(ctx));
    HOLOCAP_ASSIGN_OR_RETURN(hv.normal, l.normal.Download(ctx));
    hv.vertex.resize(static_cast<size_t>(l.width) * l.height);
    hv.normal.resize(static_cast<size_t>(l.width) * l.height);
    if (with_color) {
      HOLOCAP_ASSIGN_OR_RETURN(hv.intensity, l.intensity.Download(ctx));
      HOLOCAP_ASSIGN_OR_RETURN(hv.gradient, l.gradient.Download(ctx));
      hv.intensity.resize(static_cast<size_t>(l.width) * l.height);
      hv.gradient.resize(2 * static_cast<size_t>(l.width) * l.height);
    }
    const int w0 = view.levels[0].width, h0 = view.levels[0].height, scale = 1 << level;
    if (with_silhouette && view.has_silhouette && view.silhouette.count() >= static_cast<size_t>(w0) * h0) {
      HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_uchar> s0, view.silhouette.Download(ctx));
      hv.silhouette.assign(static_cast<size_t>(l.width) * l.height, 0);
      for (int y = 0; y < l.height; ++y)
        for (int x = 0; x < l.width; ++x)
          for (int dy = 0; dy < scale; ++dy)
            for (int dx = 0; dx < scale; ++dx)
              if (s0[static_cast<size_t>(y * scale + dy) * w0 + x * scale + dx] != 0)
                hv.silhouette[static_cast<size_t>(y) * l.width + x] = 1;
    }
    out.push_back(std::move(hv));
  }
  return out;
}

Status SolveNonRigidOnHost(const NonRigidProblem& problem, const BlockSparseStructure& structure,
                           fusion::WarpField* warp, SolveReport* report) {
  return SolveNonRigidOnHost(problem, structure, nullptr, warp, report);
}

Status SolveNonRigidOnHost(const NonRigidProblem& problem, const BlockSparseStructure& structure,
                           const std::vector<DataPair>* fixed_data, fusion::WarpField* warp, SolveReport* report) {
  const auto t0 = std::chrono::steady_clock::now();
  const NonRigidOptions& o = problem.options;
  fusion::WarpField x = *warp;
  auto associate = [&](const fusion::WarpField& at) { return fixed_data ? *fixed_data : AssociateData(problem, at); };
  std::vector<DataPair> pairs = associate(x);
  std::vector<ResidualBlock> blocks = BuildResidualBlocks(problem, structure, x, pairs);
  TermEnergies energy = EvaluateEnergies(blocks, static_cast<int>(pairs.size()));
  report->initial = report->final = energy;
  const bool has_corr = std::any_of(blocks.begin(), blocks.end(), [](const ResidualBlock& b) { return b.term == Term::kCorr; });
  if (pairs.empty() && !has_corr) {
    Fail(report, SolveTermination::kNotRun,
         "no data residual: no warped key vertex passes the depth, visibility, distance and normal gates in any view "
         "(no foreground pixels, or invalid/NaN depth) and there are no correspondences");
    report->ms = MillisecondsSince(t0);
    return OkStatus();
  }
  if (!std::isfinite(energy.total)) {
    Fail(report, SolveTermination::kFailed, "the cost at the start warp is not finite");
    report->ms = MillisecondsSince(t0);
    return OkStatus();
  }
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SparseCholesky> cholesky, SparseCholesky::Create());
  UpperMatrix upper = UpperMatrix::Build(structure);
  HOLOCAP_RETURN_IF_ERROR(cholesky->Analyze(upper.matrix));

  double mu = o.initial_mu, nu = 2.0;
  int rejections = 0;
  report->termination = SolveTermination::kMaxIterations;
  std::vector<Matrix6d> jtj;
  Eigen::VectorXd jtr;
  bool assembled = false;
  for (int it = 0; it < o.max_iterations; ++it) {
    if (energy.total == 0.0) {
      report->termination = SolveTermination::kConverged;
      break;
    }
    if (!assembled) {
      HOLOCAP_RETURN_IF_ERROR(AssembleNormalEquations(structure, blocks, &jtj, &jtr));
      assembled = true;
    }
    const Vector6d d = MeanDiagonal(structure, jtj);
    upper.Fill(structure, jtj, mu * d);
    SolveIteration rec;
    rec.mu = mu;
    ++report->iterations;
    const CholeskyOutcome fact = cholesky->Factorize(upper.matrix);
    Eigen::VectorXd dx;
    CholeskyOutcome sol = fact;
    if (fact.termination == CholeskyTermination::kSuccess) sol = cholesky->Solve(-jtr, &dx);
    if (sol.termination == CholeskyTermination::kFatal) {
      Fail(report, SolveTermination::kFailed, "CHOLMOD: " + sol.message);
      break;
    }
    bool accepted = false;
    double rel = 1.0;
    if (sol.termination == CholeskyTermination::kSuccess) {
      if (!dx.allFinite()) {
        Fail(report, SolveTermination::kFailed, "the LM step is not finite");
        break;
      }
      const double pred = -(2.0 * jtr.dot(dx) + dx.dot(MultiplyBlockSparse(structure, jtj, dx)));
      rec.predicted_decrease = pred;
      const fusion::WarpField cand = ApplyIncrement(x, dx);
      std::vector<DataPair> cand_pairs = associate(cand);
      std::vector<ResidualBlock> cand_blocks = BuildResidualBlocks(problem, structure, cand, cand_pairs);
      rec.energy = EvaluateEnergies(cand_blocks, static_cast<int>(cand_pairs.size()));
      if (std::isfinite(rec.energy.total) && pred > 0 && rec.energy.total < energy.total) {
        const double rho = (energy.total - rec.energy.total) / pred;
        mu *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
        nu = 2.0;
        rejections = 0;
        rel = (energy.total - rec.energy.total) / energy.total;
        x = cand;
        blocks = std::move(cand_blocks);
        energy = rec.energy;
        accepted = true;
        assembled = false;
      }
      if (pred <= o.relative_decrease_tol * energy.total) rel = 0.0;  // the model predicts no decrease
    }
    rec.accepted = accepted;
    report->per_iteration.push_back(rec);
    if (!accepted) {
      mu *= nu;
      nu *= 2.0;
      if (++rejections >= o.max_consecutive_rejections) {
        report->termination = SolveTermination::kNoProgress;
        break;
      }
    }
    if (rel < o.relative_decrease_tol) {
      report->termination = SolveTermination::kConverged;
      break;
    }
  }
  if (report->termination != SolveTermination::kFailed) {
    report->converged = report->termination == SolveTermination::kConverged ||
                        report->termination == SolveTermination::kNoProgress;
    report->final = energy;
    *warp = x;
    if (report->iterations > 0) report->next_mu = mu;
  }
  report->ms = MillisecondsSince(t0);
  return OkStatus();
}

Status AlignNonRigid(cl::ProgramRegistry& registry, std::span<const Eigen::Vector3f> key_vertices,
                     std::span<const Eigen::Vector3f> key_normals, const fusion::DeformationGraph& graph,
                     const fusion::DeviceViews& views, const Correspondences& correspondences,
                     const NonRigidOptions& options, fusion::WarpField* warp, SolveReport* report) {
  const auto t0 = std::chrono::steady_clock::now();
  if (warp == nullptr || report == nullptr) return InvalidArgumentError("AlignNonRigid: warp and report must not be null");
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  *report = SolveReport{};
  auto not_run = [&](std::string why) {
    Fail(report, SolveTermination::kNotRun, std::move(why));
    report->ms = MillisecondsSince(t0);
    return OkStatus();
  };
  if (key_vertices.empty()) return not_run("empty key surface: no vertices");
  if (graph.num_nodes() == 0) return not_run("empty deformation graph: no nodes");
  if (views.views.empty()) return not_run("no views");
  // One frame of the persistent solver: checks the key surface (Create) and the frame (Solve).
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<NonRigidSolver> solver,
                           NonRigidSolver::Create(registry, key_vertices, key_normals, graph));
  HOLOCAP_RETURN_IF_ERROR(solver->Solve(views, correspondences, options, warp, report));
  report->ms = MillisecondsSince(t0);
  return OkStatus();
}

}  // namespace holocap::solver
