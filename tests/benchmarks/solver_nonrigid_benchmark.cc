// The non-rigid solve (solver/non_rigid_solver.h), holocap against Ceres 2.1 on the same problem,
// and holocap's time per LM iteration at 1k/2k/4k nodes with 8 views. See docs/benchmarks.md.
//
// Scenes (tests/solver/non_rigid_test_scenes.h): a closed cylinder bent by a known smooth bend and
// rendered exactly into a ring of depth cameras (capture's rasteriser → fusion::BuildViews); the
// key is the unbent cylinder, the solve starts from the identity warp.
//   cyl66    the solver test's scene: r 5 cm, 30 cm, 30° bend, 6 views of 160², BruteForceGraph 4 cm
//            (66 nodes, 3 410 vertices)
//   tube1k/2k/4k  a human-sized tube: r 15 cm, 1.6 m, 241 × 144 side vertices (0.65 cm apart),
//            bent 0.12 rad/m (≈ 3 cm at the ends), 8 views of 512² (fx 450) at 2 m,
//            BuildDeformationGraph at 4.25 / 2.95 / 1.96 cm → 1 040 / 1 962 / 4 096 nodes
// 200 correspondences near the bent surface, every fifth an outlier beyond τ_c, make the robust
// point-to-point term active; ARAP uses its robust φ and warped-distance weights.
//
// The comparison (BM_*Fixed). holocap re-associates the data term at every evaluation; Ceres
// minimises a fixed function. To compare one energy, both sides get the SAME fixed data pairs:
// the §5.1 association at the start warp (NonRigidSolver::Associate, the pairs the device would
// pick), and holocap runs NonRigidSolver::SolveFixedData (device: nr_data_fixed instead of the
// projective search; host: the same pairs in SolveNonRigidOnHost). The energy is then exactly
//   E = λ_d Σ (n_dᵀ(p − ṽ))² + λ_c Σ c φ(‖ṽ − q‖², τ_c) + λ_r Σ_(i→j) w_ij φ(‖f_ij‖², τ_r),
// written for Ceres as cost functions with analytic Jacobians: per node a 9-double rotation
// block with a manifold whose Plus is holocap's left so(3) increment R ← exp([ω]×)R, and a
// 3-double translation block; f unscaled, loss ScaledLoss(φ_τ, 2λ·c) (Ceres' cost is ½ρ), so
// Ceres' cost IS E (checked at the start warp against holocap's host evaluator, to 1e-9).
// Ceres: LM, SPARSE_NORMAL_CHOLESKY on SuiteSparse, 2 threads, tolerances 1e-10/1e-12/1e-10.
//
// "Time to the same cost": the set-up solves Ceres to convergence (its final cost C), then finds
// for each solver the fewest LM iterations whose result is within 1e-3 of C, E ≤ C (1 + 1e-3),
// every final warp re-evaluated by holocap's host evaluator in double; each timed run is exactly
// that many iterations (device: max_iterations = k, relative_decrease_tol 0; Ceres:
// max_num_iterations = k). Counters report the final cost of the timed run. Times cover one solve:
// holocap's per-frame uploads, the loop and the read-back; Ceres' Solve (Problem built once,
// outside the timing, parameters reset between runs outside the timing).
//
// BM_DeviceTrack/<scene>/<iterations>: the tracking mode (re-association at every evaluation) on
// a persistent NonRigidSolver, exactly <iterations> LM iterations (tolerance 0, rejections do not
// stop it); the time per iteration is the slope between 1 and 11 iterations.
// BM_AlignNonRigidOneShot: the same 11 iterations through AlignNonRigid, which creates and uploads
// everything per call.
#include <benchmark/benchmark.h>
#include <ceres/ceres.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <string>

#include "core/check.h"
#include "core/se3.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/fusion_kernels.h"
#include "solver/align_non_rigid.h"
#include "solver/build_graph.h"
#include "solver/non_rigid_solver.h"
#include "solver/non_rigid_test_scenes.h"
#include "solver/solver_kernels.h"

namespace holocap {
namespace {

using solver::DataPair;
using solver::NonRigidBackend;
using solver::NonRigidOptions;
using solver::SolveReport;

constexpr double kCostTolerance = 1e-3;
constexpr int kPcgIterations[] = {10, 30, 60};  // device PCG iterations per LM step (options default: 10)

cl::ProgramRegistry& Registry() {
  static std::unique_ptr<cl::ProgramRegistry> registry = [] {
    auto ctx = cl::Context::Create();
    HOLOCAP_CHECK_OK(ctx.status());
    auto reg = cl::ProgramRegistry::Create(*ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(),
                                                  solver::EmbeddedKernels()});
    HOLOCAP_CHECK_OK(reg.status());
    HOLOCAP_CHECK_OK((*reg)->WarmUp());
    return std::move(reg).value();
  }();
  return *registry;
}

// ---------------------------------------------------------------------------------------------
// Ceres form of the energy

Eigen::Matrix3d Hat(const Eigen::Vector3d& w) {
  Eigen::Matrix3d m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}

// A rotation stored as 9 doubles (row-major) with holocap's left so(3) increment.
class LeftRotationManifold : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 9; }
  int TangentSize() const override { return 3; }
  bool Plus(const double* x, const double* delta, double* out) const override {
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(x);
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> Rp(out);
    Rp = So3Exp(Eigen::Vector3d(delta[0], delta[1], delta[2])) * R;
    return true;
  }
  // ∂(exp([δ]×)R)/∂δ_i at 0 = [e_i]× R, column i of the 9 × 3 row-major Jacobian.
  bool PlusJacobian(const double* x, double* jacobian) const override {
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(x);
    for (int i = 0; i < 3; ++i) {
      const Eigen::Matrix3d D = Hat(Eigen::Vector3d::Unit(i)) * R;
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) jacobian[(3 * a + b) * 3 + i] = D(a, b);
    }
    return true;
  }
  bool Minus(const double* y, const double* x, double* out) const override {
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> Y(y), X(x);
    const Eigen::AngleAxisd aa(Eigen::Matrix3d(Y * X.transpose()));
    const Eigen::Vector3d w = aa.angle() * aa.axis();
    std::copy(w.data(), w.data() + 3, out);
    return true;
  }
  // The left inverse of PlusJacobian: its columns are orthogonal with squared norm 2.
  bool MinusJacobian(const double* x, double* jacobian) const override {
    double plus[27];
    PlusJacobian(x, plus);
    for (int i = 0; i < 3; ++i)
      for (int r = 0; r < 9; ++r) jacobian[i * 9 + r] = 0.5 * plus[r * 3 + i];
    return true;
  }
};

// φ(s, τ) of §5.9 as a Ceres loss (Ceres applies ½ρ; the 2λ scale is a ScaledLoss around it).
class PhiLoss : public ceres::LossFunction {
 public:
  explicit PhiLoss(double tau) : t2_(tau * tau) {}
  void Evaluate(double s, double rho[3]) const override {
    if (s < t2_) {
      rho[0] = s * (1.0 - s / (2.0 * t2_));
      rho[1] = 1.0 - s / t2_;
      rho[2] = -1.0 / t2_;
    } else {
      rho[0] = 0.5 * t2_;
      rho[1] = 0.0;
      rho[2] = 0.0;
    }
  }

 private:
  double t2_;
};

// The skinned warp of one key vertex: ṽ = G (Σ_s w_s (R_s (x − g_s) + g_s + t_s)), parameter blocks
// (R_0, t_0, R_1, t_1, …); `residual_rows` rows of A · ṽ (+ c) with A given per residual type.
struct SkinnedVertex {
  Eigen::Vector3d x;
  int count = 0;
  double w[4];
  Eigen::Vector3d g[4];
  Eigen::Matrix3d GR;
  Eigen::Vector3d Gt;
  // ṽ and, when wanted, the row-major 3×9 / 3×3 Jacobians of ṽ per node slot.
  Eigen::Vector3d Warp(double const* const* p, Eigen::Matrix<double, 3, 9>* dR, Eigen::Matrix3d* dt) const {
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    double total = 0;
    for (int s = 0; s < count; ++s) {
      const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(p[2 * s]);
      const Eigen::Map<const Eigen::Vector3d> t(p[2 * s + 1]);
      const Eigen::Vector3d d = x - g[s];
      b += w[s] * (R * d + g[s] + t);
      total += w[s];
      if (dR != nullptr) {
        // ∂ṽ/∂R(a, c) = w G[:, a] d_c.
        for (int a = 0; a < 3; ++a)
          for (int c = 0; c < 3; ++c) dR[s].col(3 * a + c) = w[s] * GR.col(a) * d(c);
        dt[s] = w[s] * GR;
      }
    }
    if (!(total > 0)) b = x;
    return GR * b + Gt;
  }
};

class DataCost : public ceres::CostFunction {
 public:
  DataCost(SkinnedVertex v, const Eigen::Vector3d& point, const Eigen::Vector3d& normal)
      : v_(std::move(v)), p_(point), n_(normal) {
    set_num_residuals(1);
    for (int s = 0; s < v_.count; ++s) {
      mutable_parameter_block_sizes()->push_back(9);
      mutable_parameter_block_sizes()->push_back(3);
    }
  }
  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    Eigen::Matrix<double, 3, 9> dR[4];
    Eigen::Matrix3d dt[4];
    const Eigen::Vector3d vt = v_.Warp(p, jacobians ? dR : nullptr, dt);
    residuals[0] = n_.dot(p_ - vt);
    if (jacobians != nullptr)
      for (int s = 0; s < v_.count; ++s) {
        if (jacobians[2 * s]) {
          Eigen::Map<Eigen::Matrix<double, 1, 9>> J(jacobians[2 * s]);
          J = -n_.transpose() * dR[s];
        }
        if (jacobians[2 * s + 1]) {
          Eigen::Map<Eigen::Matrix<double, 1, 3>> J(jacobians[2 * s + 1]);
          J = -n_.transpose() * dt[s];
        }
      }
    return true;
  }

 private:
  SkinnedVertex v_;
  Eigen::Vector3d p_, n_;
};

class CorrCost : public ceres::CostFunction {
 public:
  CorrCost(SkinnedVertex v, const Eigen::Vector3d& target) : v_(std::move(v)), q_(target) {
    set_num_residuals(3);
    for (int s = 0; s < v_.count; ++s) {
      mutable_parameter_block_sizes()->push_back(9);
      mutable_parameter_block_sizes()->push_back(3);
    }
  }
  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    Eigen::Matrix<double, 3, 9> dR[4];
    Eigen::Matrix3d dt[4];
    const Eigen::Vector3d f = v_.Warp(p, jacobians ? dR : nullptr, dt) - q_;
    std::copy(f.data(), f.data() + 3, residuals);
    if (jacobians != nullptr)
      for (int s = 0; s < v_.count; ++s) {
        if (jacobians[2 * s]) {
          Eigen::Map<Eigen::Matrix<double, 3, 9, Eigen::RowMajor>> J(jacobians[2 * s]);
          J = dR[s];
        }
        if (jacobians[2 * s + 1]) {
          Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J(jacobians[2 * s + 1]);
          J = dt[s];
        }
      }
    return true;
  }

 private:
  SkinnedVertex v_;
  Eigen::Vector3d q_;
};

// f_ij = R_i(g_j − g_i) + g_i + t_i − (g_j + t_j); blocks (R_i, t_i, t_j).
class RegCost : public ceres::SizedCostFunction<3, 9, 3, 3> {
 public:
  RegCost(const Eigen::Vector3d& gi, const Eigen::Vector3d& gj) : gi_(gi), gj_(gj) {}
  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(p[0]);
    const Eigen::Map<const Eigen::Vector3d> ti(p[1]), tj(p[2]);
    const Eigen::Vector3d e = gj_ - gi_;
    const Eigen::Vector3d f = R * e + gi_ + ti - gj_ - tj;
    std::copy(f.data(), f.data() + 3, residuals);
    if (jacobians != nullptr) {
      if (jacobians[0]) {
        Eigen::Map<Eigen::Matrix<double, 3, 9, Eigen::RowMajor>> J(jacobians[0]);
        J.setZero();
        for (int a = 0; a < 3; ++a)
          for (int c = 0; c < 3; ++c) J(a, 3 * a + c) = e(c);
      }
      if (jacobians[1]) {
          Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J(jacobians[1]);
          J.setIdentity();
        }
      if (jacobians[2]) {
          Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J(jacobians[2]);
          J = -Eigen::Matrix3d::Identity();
        }
    }
    return true;
  }

 private:
  Eigen::Vector3d gi_, gj_;
};

// The holocap energy over fixed pairs as a Ceres problem on per-node (R 9, t 3) blocks.
struct CeresProblem {
  std::vector<double> rotations, translations;  // 9 / 3 per node
  std::unique_ptr<ceres::Problem> problem;

  void Reset(const fusion::WarpField& w) {
    const int n = w.num_nodes();
    rotations.resize(9 * n);
    translations.resize(3 * n);
    for (int k = 0; k < n; ++k) {
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) rotations[9 * k + 3 * a + b] = w.node_rotations[k](a, b);
      for (int a = 0; a < 3; ++a) translations[3 * k + a] = w.node_translations[k](a);
    }
  }
  fusion::WarpField Warp(const fusion::WarpField& like) const {
    fusion::WarpField w = like;
    for (int k = 0; k < w.num_nodes(); ++k) {
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) w.node_rotations[k](a, b) = static_cast<float>(rotations[9 * k + 3 * a + b]);
      for (int a = 0; a < 3; ++a) w.node_translations[k](a) = static_cast<float>(translations[3 * k + a]);
    }
    return w;
  }

  void Build(const solver::NonRigidProblem& hp, const solver::BlockSparseStructure& structure,
             const std::vector<DataPair>& pairs, const fusion::WarpField& start) {
    Reset(start);
    const fusion::DeformationGraph& graph = *hp.graph;
    const NonRigidOptions& o = hp.options;
    problem = std::make_unique<ceres::Problem>();
    auto* manifold = new LeftRotationManifold;  // owned by the problem
    for (int k = 0; k < graph.num_nodes(); ++k) {
      problem->AddParameterBlock(&rotations[9 * k], 9, manifold);
      problem->AddParameterBlock(&translations[3 * k], 3);
    }
    auto skinned = [&](int v) {
      SkinnedVertex s;
      s.x = hp.vertices[v].cast<double>();
      s.GR = start.global.linear();
      s.Gt = start.global.translation();
      for (int slot = 0; slot < fusion::kSkinNeighbours; ++slot) {
        const int k = graph.vertex_nodes[v][slot];
        if (k < 0) continue;
        s.w[s.count] = graph.vertex_weights[v][slot];
        s.g[s.count] = graph.node_positions[k].cast<double>();
        ++s.count;
      }
      return s;
    };
    auto blocks_of = [&](int v) {
      std::vector<double*> b;
      for (int slot = 0; slot < fusion::kSkinNeighbours; ++slot) {
        const int k = graph.vertex_nodes[v][slot];
        if (k < 0) continue;
        b.push_back(&rotations[9 * k]);
        b.push_back(&translations[3 * k]);
      }
      return b;
    };
    ceres::LossFunction* data_loss = new ceres::ScaledLoss(nullptr, 2.0 * o.data_weight, ceres::TAKE_OWNERSHIP);
    if (o.data_weight > 0)
      for (const DataPair& p : pairs)
        problem->AddResidualBlock(new DataCost(skinned(p.vertex), p.point, p.normal), data_loss, blocks_of(p.vertex));
    if (o.corr_weight > 0)
      for (const solver::Correspondence& c : hp.correspondences) {
        if (!(c.confidence > 0)) continue;
        problem->AddResidualBlock(new CorrCost(skinned(c.vertex), c.target.cast<double>()),
                                  new ceres::ScaledLoss(new PhiLoss(o.corr_tau_m), 2.0 * o.corr_weight * c.confidence,
                                                        ceres::TAKE_OWNERSHIP),
                                  blocks_of(c.vertex));
      }
    if (o.reg_weight > 0)
      for (int e = 0; e < structure.num_edges(); ++e) {
        const int i = structure.edge_source[e], j = structure.edge_target[e];
        problem->AddResidualBlock(
            new RegCost(graph.node_positions[i].cast<double>(), graph.node_positions[j].cast<double>()),
            new ceres::ScaledLoss(new PhiLoss(o.reg_tau_m), 2.0 * double(o.reg_weight) * hp.edge_weights[e],
                                  ceres::TAKE_OWNERSHIP),
            {&rotations[9 * i], &translations[3 * i], &translations[3 * j]});
      }
  }
};

ceres::Solver::Options CeresOptions(int max_iterations) {
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  o.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  o.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  o.num_threads = 2;
  o.max_num_iterations = max_iterations;
  o.function_tolerance = 1e-10;
  o.gradient_tolerance = 1e-12;
  o.parameter_tolerance = 1e-10;
  o.logging_type = ceres::SILENT;
  return o;
}

// ---------------------------------------------------------------------------------------------
// Scenes

struct SceneSpec {
  std::string name;
  bool tube = false;
  float spacing_m = 0.04f;
};

struct Scene {
  SceneSpec spec;
  TriangleMesh key, gt;
  fusion::DeformationGraph graph;
  calib::Rig rig;
  capture::FrameSet set;
  fusion::DeviceViews views;
  solver::Correspondences corr;
  NonRigidOptions options;
  fusion::WarpField start;
  std::unique_ptr<solver::NonRigidSolver> solver;
  // Fixed-association comparison, filled by PrepareComparison().
  bool compared = false;
  std::vector<DataPair> pairs;
  CeresProblem ceres;
  double ceres_initial = 0, ceres_final = 0, holocap_initial = 0, target = 0;
  int ceres_iterations = 0, ceres_k = 0, host_k = -1;
  double host_final = 0, ceres_k_final = 0;
  std::map<int, std::pair<int, double>> device_k;  // per PCG iteration count: (LM iterations, E)
  double ceres_converged_ms = 0;
};

// holocap's host evaluator (double) of the fixed-pair energy at `w`: the common yardstick.
double FixedEnergy(const Scene& s, const fusion::WarpField& w) {
  const solver::NonRigidProblem& p = s.solver->problem();
  return solver::EvaluateEnergies(solver::BuildResidualBlocks(p, s.solver->structure(), w, s.pairs),
                                  static_cast<int>(s.pairs.size()))
      .total;
}

std::unique_ptr<Scene> MakeScene(const SceneSpec& spec) {
  auto s = std::make_unique<Scene>();
  s->spec = spec;
  testing::Bend bend;
  if (spec.tube) {
    s->key = testing::MakeClosedCylinder(0.15f, 1.6f, 241, 144, 12);
    bend.kappa = 0.12;
    solver::BuildGraphOptions go;
    go.node_spacing_m = spec.spacing_m;
    go.max_nodes = 6000;
    auto g = solver::BuildDeformationGraph(s->key, go);
    HOLOCAP_CHECK_OK(g.status());
    s->graph = std::move(g).value();
  } else {
    s->key = testing::MakeClosedCylinder(0.05f, 0.30f, 61, 48, 5);
    s->graph = testing::BruteForceGraph(s->key, 0.04f);
  }
  s->gt = bend.Apply(s->key);
  if (spec.tube) testing::RenderRing(s->gt, 8, 2.0, 512, 450.0, &s->rig, &s->set);
  else testing::RenderRing(s->gt, 6, 0.7, 160, 200.0, &s->rig, &s->set);
  HOLOCAP_CHECK_OK(fusion::BuildViews(Registry(), s->set, s->rig, {}, &s->views));
  std::mt19937 prng(4);
  for (int i = 0; i < 200; ++i) {
    const int v = static_cast<int>(prng() % s->key.vertices.size());
    const Eigen::Vector3f off = (i % 5 == 0) ? Eigen::Vector3f(0.3f, 0, 0) : Eigen::Vector3f(0.003f, -0.002f, 0.001f);
    s->corr.push_back({v, s->gt.vertices[v] + off, 0.5f + 0.1f * (i % 5)});
  }
  s->start = fusion::WarpField::Identity(s->graph.num_nodes());
  auto solver = solver::NonRigidSolver::Create(Registry(), s->key.vertices, s->key.normals, s->graph);
  HOLOCAP_CHECK_OK(solver.status());
  s->solver = std::move(solver).value();
  std::fprintf(stderr, "[scene %s] %zu vertices, %d nodes, %d blocks, %d directed edges, %zu views\n",
               spec.name.c_str(), s->key.vertices.size(), s->graph.num_nodes(), s->solver->structure().num_blocks(),
               s->solver->structure().num_edges(), s->views.views.size());
  return s;
}

Scene& GetScene(const SceneSpec& spec) {
  static std::map<std::string, std::unique_ptr<Scene>> scenes;
  auto it = scenes.find(spec.name);
  if (it == scenes.end()) it = scenes.emplace(spec.name, MakeScene(spec)).first;
  return *it->second;
}

NonRigidOptions FixedIterations(const NonRigidOptions& base, NonRigidBackend backend, int iterations) {
  NonRigidOptions o = base;
  o.backend = backend;
  o.max_iterations = iterations;
  o.relative_decrease_tol = 0;        // never stop early: exactly `iterations` LM iterations …
  o.max_consecutive_rejections = 60;  // … unless 60 rejections in a row
  return o;
}

// The fewest LM iterations with which `backend` reaches the target (−1 when 100 do not).
int FindIterations(Scene& s, NonRigidBackend backend, int pcg_iterations, double* final_cost) {
  fusion::WarpField w = s.start;
  SolveReport r;
  NonRigidOptions base = s.options;
  base.pcg_iterations = pcg_iterations;
  HOLOCAP_CHECK_OK(s.solver->SolveFixedData(s.pairs, s.corr, FixedIterations(base, backend, 100), &w, &r));
  int k = -1;
  for (size_t i = 0; i < r.per_iteration.size(); ++i)
    if (r.per_iteration[i].accepted && r.per_iteration[i].energy.total <= s.target) {
      k = static_cast<int>(i) + 1;
      break;
    }
  if (k < 0) {
    *final_cost = FixedEnergy(s, w);
    return -1;
  }
  // Confirm with the double evaluator on the returned warp (the device's energies are float sums).
  for (; k <= 100; ++k) {
    w = s.start;
    HOLOCAP_CHECK_OK(s.solver->SolveFixedData(s.pairs, s.corr, FixedIterations(base, backend, k), &w, &r));
    *final_cost = FixedEnergy(s, w);
    if (*final_cost <= s.target) return k;
  }
  return -1;
}

void PrepareComparison(Scene& s) {
  if (s.compared) return;
  s.compared = true;
  auto pairs = s.solver->Associate(s.views, s.options, s.start);
  HOLOCAP_CHECK_OK(pairs.status());
  s.pairs = std::move(pairs).value();
  // A first solve fills problem() with this frame's edge weights, correspondences and options.
  fusion::WarpField w = s.start;
  SolveReport r;
  HOLOCAP_CHECK_OK(s.solver->SolveFixedData(s.pairs, s.corr, FixedIterations(s.options, NonRigidBackend::kHostCholmod, 1), &w, &r));
  s.holocap_initial = FixedEnergy(s, s.start);
  s.ceres.Build(s.solver->problem(), s.solver->structure(), s.pairs, s.start);
  ceres::Solver::Summary summary;
  const auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(CeresOptions(200), s.ceres.problem.get(), &summary);
  const std::string message = summary.message;
  s.ceres_converged_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  s.ceres_initial = summary.initial_cost;
  s.ceres_final = summary.final_cost;
  s.ceres_iterations = static_cast<int>(summary.iterations.size()) - 1;
  s.target = s.ceres_final * (1.0 + kCostTolerance);
  for (const ceres::IterationSummary& it : summary.iterations)
    if (it.iteration > 0 && it.cost <= s.target) {
      s.ceres_k = it.iteration;
      break;
    }
  s.ceres.Reset(s.start);
  ceres::Solver::Options ko = CeresOptions(s.ceres_k);
  ceres::Solve(ko, s.ceres.problem.get(), &summary);
  s.ceres_k_final = FixedEnergy(s, s.ceres.Warp(s.start));
  std::fprintf(stderr, "[compare %s] Ceres, %d iterations (to the target):\n%s\n", s.spec.name.c_str(), s.ceres_k,
               summary.FullReport().c_str());
  for (int pcg : kPcgIterations) {
    double e = 0;
    const int k = FindIterations(s, NonRigidBackend::kDevicePcg, pcg, &e);
    s.device_k[pcg] = {k, e};
  }
  s.host_k = FindIterations(s, NonRigidBackend::kHostCholmod, s.options.pcg_iterations, &s.host_final);
  std::fprintf(stderr,
               "[compare %s] %zu fixed data pairs; E(start): holocap %.9g, Ceres %.9g (rel diff %.2e)\n"
               "  Ceres converged: E %.9g after %d iterations (%s, %.0f ms); target E <= %.9g (1e-3)\n"
               "  iterations to target: Ceres %d (E %.9g), holocap host %d (E %.9g)\n",
               s.spec.name.c_str(), s.pairs.size(), s.holocap_initial, s.ceres_initial,
               std::abs(s.ceres_initial - s.holocap_initial) / s.holocap_initial, s.ceres_final, s.ceres_iterations,
               message.c_str(), s.ceres_converged_ms, s.target, s.ceres_k, s.ceres_k_final, s.host_k, s.host_final);
  for (const auto& [pcg, ke] : s.device_k)
    std::fprintf(stderr, "  holocap device, %d PCG iterations per step: %d LM iterations (E %.9g)\n", pcg, ke.first,
                 ke.second);
}

const SceneSpec kScenes[] = {
    {"cyl66", false, 0.04f},
    {"tube1k", true, 0.0425f},
    {"tube2k", true, 0.0295f},
    {"tube4k", true, 0.0196f},
};

void BM_HolocapFixed(benchmark::State& state, SceneSpec spec, NonRigidBackend backend) {
  Scene& s = GetScene(spec);
  PrepareComparison(s);
  const int pcg = static_cast<int>(state.range(0));
  const int k = backend == NonRigidBackend::kDevicePcg ? s.device_k.at(pcg).first : s.host_k;
  if (k < 0) {
    state.SkipWithError("holocap does not reach the Ceres cost within 1e-3 in 100 iterations");
    return;
  }
  NonRigidOptions base = s.options;
  base.pcg_iterations = pcg;
  // fused:1 runs the PCG loop as the single-work-group kernel whatever the size, fused:0 as the
  // 6-launch loop (the same floats either way: AlignNonRigidTest.DevicePcgMatchesCholmod…).
  base.pcg_fused_max_nodes = state.range(1) ? std::numeric_limits<int>::max() : 0;
  const NonRigidOptions o = FixedIterations(base, backend, k);
  fusion::WarpField w;
  SolveReport r;
  for (auto _ : state) {
    w = s.start;
    HOLOCAP_CHECK_OK(s.solver->SolveFixedData(s.pairs, s.corr, o, &w, &r));
  }
  state.counters["iterations"] = k;
  state.counters["final_cost"] = FixedEnergy(s, w);
  state.counters["ceres_cost"] = s.ceres_final;
  state.counters["nodes"] = s.graph.num_nodes();
}

void BM_CeresFixed(benchmark::State& state, SceneSpec spec, bool converged) {
  Scene& s = GetScene(spec);
  PrepareComparison(s);
  const ceres::Solver::Options o = CeresOptions(converged ? 200 : s.ceres_k);
  ceres::Solver::Summary summary;
  for (auto _ : state) {
    state.PauseTiming();
    s.ceres.Reset(s.start);
    state.ResumeTiming();
    ceres::Solve(o, s.ceres.problem.get(), &summary);
  }
  state.counters["iterations"] = static_cast<double>(summary.iterations.size()) - 1;
  state.counters["final_cost"] = FixedEnergy(s, s.ceres.Warp(s.start));
  state.counters["ceres_cost"] = s.ceres_final;
  state.counters["nodes"] = s.graph.num_nodes();
}

void BM_DeviceTrack(benchmark::State& state, SceneSpec spec) {
  Scene& s = GetScene(spec);
  const NonRigidOptions o = FixedIterations(s.options, NonRigidBackend::kDevicePcg, static_cast<int>(state.range(0)));
  fusion::WarpField w;
  SolveReport r;
  for (auto _ : state) {
    w = s.start;
    HOLOCAP_CHECK_OK(s.solver->Solve(s.views, s.corr, o, &w, &r));
  }
  state.counters["iterations"] = r.iterations;
  state.counters["final_cost"] = r.final.total;
  state.counters["data_residuals"] = r.final.data_residuals;
  state.counters["nodes"] = s.graph.num_nodes();
}

void BM_HostTrack(benchmark::State& state, SceneSpec spec) {
  Scene& s = GetScene(spec);
  const NonRigidOptions o = FixedIterations(s.options, NonRigidBackend::kHostCholmod, static_cast<int>(state.range(0)));
  fusion::WarpField w;
  SolveReport r;
  for (auto _ : state) {
    w = s.start;
    HOLOCAP_CHECK_OK(s.solver->Solve(s.views, s.corr, o, &w, &r));
  }
  state.counters["iterations"] = r.iterations;
  state.counters["final_cost"] = r.final.total;
  state.counters["nodes"] = s.graph.num_nodes();
}

void BM_AlignNonRigidOneShot(benchmark::State& state, SceneSpec spec) {
  Scene& s = GetScene(spec);
  const NonRigidOptions o = FixedIterations(s.options, NonRigidBackend::kDevicePcg, static_cast<int>(state.range(0)));
  fusion::WarpField w;
  SolveReport r;
  for (auto _ : state) {
    w = s.start;
    HOLOCAP_CHECK_OK(solver::AlignNonRigid(Registry(), s.key.vertices, s.key.normals, s.graph, s.views, s.corr, o, &w, &r));
  }
  state.counters["iterations"] = r.iterations;
  state.counters["final_cost"] = r.final.total;
  state.counters["nodes"] = s.graph.num_nodes();
}

void RegisterAll() {
  for (const SceneSpec& spec : kScenes) {
    const std::string n = spec.name;
    auto* device = benchmark::RegisterBenchmark(("BM_HolocapDeviceFixed/" + n).c_str(), BM_HolocapFixed, spec,
                                                NonRigidBackend::kDevicePcg);
    for (int pcg : kPcgIterations)
      for (int fused : {0, 1}) device->Args({pcg, fused});
    device->ArgNames({"pcg", "fused"})->Unit(benchmark::kMillisecond)->UseRealTime();
    benchmark::RegisterBenchmark(("BM_HolocapHostFixed/" + n).c_str(), BM_HolocapFixed, spec, NonRigidBackend::kHostCholmod)
        ->Args({10, 0})->ArgNames({"pcg", "fused"})->Unit(benchmark::kMillisecond)->UseRealTime();
    benchmark::RegisterBenchmark(("BM_CeresFixed/" + n).c_str(), BM_CeresFixed, spec, false)
        ->Unit(benchmark::kMillisecond)->UseRealTime();
    benchmark::RegisterBenchmark(("BM_CeresFixedConverged/" + n).c_str(), BM_CeresFixed, spec, true)
        ->Unit(benchmark::kMillisecond)->UseRealTime();
    benchmark::RegisterBenchmark(("BM_DeviceTrack/" + n).c_str(), BM_DeviceTrack, spec)
        ->Arg(1)->Arg(11)->Unit(benchmark::kMillisecond)->UseRealTime();
    benchmark::RegisterBenchmark(("BM_HostTrack/" + n).c_str(), BM_HostTrack, spec)
        ->Arg(1)->Arg(11)->Unit(benchmark::kMillisecond)->UseRealTime();
    benchmark::RegisterBenchmark(("BM_AlignNonRigidOneShot/" + n).c_str(), BM_AlignNonRigidOneShot, spec)
        ->Arg(11)->Unit(benchmark::kMillisecond)->UseRealTime();
  }
}

}  // namespace
}  // namespace holocap

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  holocap::RegisterAll();
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
