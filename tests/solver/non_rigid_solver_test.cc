// NonRigidSolver (the persistent solver) and the fixed-data mode: nr_data_fixed's normal equations
// against the host reference on the same pairs, reuse across frames against fresh one-shot solves,
// and fixed-data solves on both backends reaching the same energy. Scene: the bent cylinder of
// align_non_rigid_test.cc (r 5 cm, 30 cm, 30°, 6 views of 160²).
#include "solver/non_rigid_solver.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/se3.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "non_rigid_test_scenes.h"
#include "solver/align_non_rigid.h"
#include "solver/solver_kernels.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

using fusion::WarpField;

class NonRigidSolverTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                       fusion::EmbeddedKernels(), EmbeddedKernels()}));
    key_ = testing::MakeClosedCylinder(0.05f, 0.30f, 61, 48, 5);
    gt_ = testing::Bend{}.Apply(key_);
    graph_ = testing::BruteForceGraph(key_, 0.04f);
    testing::RenderRing(gt_, 6, 0.7, 160, 200.0, &rig_, &set_);
    ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, {}, &views_));
    ASSERT_OK_AND_ASSIGN(solver_, NonRigidSolver::Create(*registry_, key_.vertices, key_.normals, graph_));
  }
  // Part of the way to the bend with per-node noise (a non-trivial warp).
  WarpField PartialBend(double fraction, uint32_t seed) const {
    std::mt19937 prng(seed);
    std::normal_distribution<float> nd(0.0f, 1.0f);
    testing::Bend bend;
    bend.kappa *= fraction;
    WarpField w = WarpField::Identity(graph_.num_nodes());
    for (int k = 0; k < graph_.num_nodes(); ++k) {
      const Eigen::Vector3d g = graph_.node_positions[k].cast<double>();
      const Eigen::Vector3d noise(0.03 * nd(prng), 0.03 * nd(prng), 0.03 * nd(prng));
      w.node_rotations[k] = (So3Exp(noise) * Eigen::AngleAxisd(-bend.kappa * g.y(), Eigen::Vector3d::UnitZ()).toRotationMatrix()).cast<float>();
      w.node_translations[k] = (bend.Point(g) - g).cast<float>() + Eigen::Vector3f(0.002f * nd(prng), 0.002f * nd(prng), 0.002f * nd(prng));
    }
    return w;
  }
  Correspondences SomeCorrespondences(int count, uint32_t seed) const {
    std::mt19937 prng(seed);
    Correspondences c;
    for (int i = 0; i < count; ++i) {
      const int v = static_cast<int>(prng() % key_.vertices.size());
      const Eigen::Vector3f off = (i % 5 == 0) ? Eigen::Vector3f(0.3f, 0, 0) : Eigen::Vector3f(0.003f, -0.002f, 0.001f);
      c.push_back({v, gt_.vertices[v] + off, 0.5f + 0.1f * (i % 5)});
    }
    return c;
  }
  NonRigidProblem HostProblem(const Correspondences& corr, const NonRigidOptions& options) const {
    NonRigidProblem p;
    p.graph = &graph_;
    p.vertices = key_.vertices;
    p.normals = key_.normals;
    p.correspondences = corr;
    p.edge_weights = RegularizerEdgeWeights(graph_, solver_->structure(), WarpField::Identity(graph_.num_nodes()),
                                            options.reg_sigma_m);
    p.options = options;
    return p;
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
  TriangleMesh key_, gt_;
  fusion::DeformationGraph graph_;
  calib::Rig rig_;
  capture::FrameSet set_;
  fusion::DeviceViews views_;
  std::unique_ptr<NonRigidSolver> solver_;
};

// nr_data_fixed: the device evaluation and assembly with fixed pairs (taken at one warp, evaluated
// at another, so the residuals are not those of the association) against the host's double
// per-residual reference on the same pairs.
TEST_F(NonRigidSolverTest, FixedDataNormalEquationsMatchHostReference) {
  const NonRigidOptions options;
  const Correspondences corr = SomeCorrespondences(150, 7);
  const NonRigidProblem problem = HostProblem(corr, options);
  ASSERT_OK_AND_ASSIGN(std::vector<DataPair> pairs, solver_->Associate(views_, options, PartialBend(0.5, 1)));
  ASSERT_GT(pairs.size(), 1000u);
  const WarpField at = PartialBend(0.7, 2);
  const std::vector<ResidualBlock> blocks = BuildResidualBlocks(problem, solver_->structure(), at, pairs);
  const TermEnergies host_e = EvaluateEnergies(blocks, static_cast<int>(pairs.size()));
  std::vector<Matrix6d> host_h;
  Eigen::VectorXd host_g;
  ASSERT_OK(AssembleNormalEquations(solver_->structure(), blocks, &host_h, &host_g));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<NonRigidDevice> device,
                       NonRigidDevice::Create(*registry_, problem, solver_->structure()));
  ASSERT_OK_AND_ASSIGN(DeviceNormalEquations dev, device->Assemble(problem, nullptr, &pairs, at));
  double dh = 0, nh = 0;
  for (int b = 0; b < solver_->structure().num_blocks(); ++b) {
    dh += (dev.jtj[b] - host_h[b]).squaredNorm();
    nh += host_h[b].squaredNorm();
  }
  const double rel_h = std::sqrt(dh / nh), rel_g = (dev.jtr - host_g).norm() / host_g.norm();
  std::printf("  %zu fixed pairs; relative difference JᵀJ %.2e, Jᵀr %.2e; E_data host %.6g device %.6g\n", pairs.size(),
              rel_h, rel_g, host_e.data, dev.energy.data);
  EXPECT_EQ(dev.energy.data_residuals, static_cast<int>(pairs.size()));
  EXPECT_GT(host_e.data, 0.0);
  EXPECT_LT(rel_h, 1e-4);
  EXPECT_LT(rel_g, 1e-4);
  EXPECT_NEAR(dev.energy.data, host_e.data, 1e-4 * host_e.data);
  EXPECT_NEAR(dev.energy.corr, host_e.corr, 1e-4 * host_e.corr);
  EXPECT_NEAR(dev.energy.reg, host_e.reg, 1e-4 * host_e.reg);

  // The pairs of the association at `at` give the same device system as re-associating there.
  ASSERT_OK_AND_ASSIGN(std::vector<DataPair> here, solver_->Associate(views_, options, at));
  ASSERT_OK_AND_ASSIGN(DeviceNormalEquations fixed, device->Assemble(problem, nullptr, &here, at));
  ASSERT_OK_AND_ASSIGN(DeviceNormalEquations live, device->Assemble(problem, &views_, nullptr, at));
  EXPECT_EQ(fixed.energy.data_residuals, live.energy.data_residuals);
  EXPECT_NEAR(fixed.energy.total, live.energy.total, 1e-6 * live.energy.total);
  EXPECT_LT((fixed.jtr - live.jtr).norm(), 1e-6 * live.jtr.norm());
}

// One persistent solver, several frames in a row (and a backend switch between them): every solve
// equals a fresh one-shot AlignNonRigid from the same start, so nothing of a previous frame (LM
// state, stop flag, correspondences, buffer contents) leaks into the next.
TEST_F(NonRigidSolverTest, ReuseAcrossFramesMatchesOneShotSolves) {
  NonRigidOptions options;
  options.max_iterations = 6;
  const Correspondences corr_a = SomeCorrespondences(100, 3), corr_b;
  struct Frame {
    WarpField start;
    const Correspondences* corr;
    NonRigidBackend backend;
  };
  const Frame frames[] = {{PartialBend(0.3, 4), &corr_a, NonRigidBackend::kDevicePcg},
                          {WarpField::Identity(graph_.num_nodes()), &corr_b, NonRigidBackend::kDevicePcg},
                          {PartialBend(0.6, 5), &corr_a, NonRigidBackend::kHostCholmod},
                          {PartialBend(0.3, 4), &corr_a, NonRigidBackend::kDevicePcg}};
  for (const Frame& f : frames) {
    options.backend = f.backend;
    WarpField reused = f.start, fresh = f.start;
    SolveReport r_reused, r_fresh;
    ASSERT_OK(solver_->Solve(views_, *f.corr, options, &reused, &r_reused));
    ASSERT_OK(AlignNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, *f.corr, options, &fresh, &r_fresh));
    std::printf("  %s: %d iterations, E %.6g → %.6g (one-shot %.6g → %.6g)\n",
                f.backend == NonRigidBackend::kDevicePcg ? "device" : "host", r_reused.iterations, r_reused.initial.total,
                r_reused.final.total, r_fresh.initial.total, r_fresh.final.total);
    EXPECT_TRUE(r_reused.failure.empty()) << r_reused.failure;
    EXPECT_LT(r_reused.final.total, r_reused.initial.total);
    EXPECT_EQ(r_reused.iterations, r_fresh.iterations);
    EXPECT_EQ(r_reused.initial.total, r_fresh.initial.total);
    EXPECT_EQ(r_reused.final.total, r_fresh.final.total);
    float max_diff = 0;
    for (int k = 0; k < graph_.num_nodes(); ++k)
      max_diff = std::max({max_diff, (reused.node_rotations[k] - fresh.node_rotations[k]).cwiseAbs().maxCoeff(),
                           (reused.node_translations[k] - fresh.node_translations[k]).cwiseAbs().maxCoeff()});
    EXPECT_EQ(max_diff, 0.0f);
  }
}

// Fixed data from the start warp, both backends: the same fixed energy goes down to the same value
// (device float PCG vs host double CHOLMOD), and the device's start energy is the host's.
TEST_F(NonRigidSolverTest, FixedDataSolvesAgreeAcrossBackends) {
  NonRigidOptions options;
  options.max_iterations = 30;
  options.pcg_iterations = 30;
  const Correspondences corr = SomeCorrespondences(100, 9);
  const WarpField start = WarpField::Identity(graph_.num_nodes());
  ASSERT_OK_AND_ASSIGN(std::vector<DataPair> pairs, solver_->Associate(views_, options, start));
  WarpField host_w = start, dev_w = start;
  SolveReport host_r, dev_r;
  options.backend = NonRigidBackend::kHostCholmod;
  ASSERT_OK(solver_->SolveFixedData(pairs, corr, options, &host_w, &host_r));
  options.backend = NonRigidBackend::kDevicePcg;
  ASSERT_OK(solver_->SolveFixedData(pairs, corr, options, &dev_w, &dev_r));
  const NonRigidProblem problem = HostProblem(corr, options);
  auto energy = [&](const WarpField& w) {
    return EvaluateEnergies(BuildResidualBlocks(problem, solver_->structure(), w, pairs), static_cast<int>(pairs.size()));
  };
  const double e0 = energy(start).total, eh = energy(host_w).total, ed = energy(dev_w).total;
  std::printf("  %zu pairs; E start %.6g; host %s %d it → %.8g; device %s %d it → %.8g\n", pairs.size(), e0,
              ToString(host_r.termination), host_r.iterations, eh, ToString(dev_r.termination), dev_r.iterations, ed);
  EXPECT_TRUE(host_r.failure.empty()) << host_r.failure;
  EXPECT_TRUE(dev_r.failure.empty()) << dev_r.failure;
  EXPECT_NEAR(dev_r.initial.total, e0, 1e-5 * e0);
  EXPECT_NEAR(host_r.initial.total, e0, 1e-12 * e0);
  EXPECT_LT(eh, 0.9 * e0);
  EXPECT_NEAR(ed, eh, 1e-4 * eh);
  // Every pair stays in the energy (fixed), unlike the projective solve.
  EXPECT_EQ(dev_r.final.data_residuals, static_cast<int>(pairs.size()));
  EXPECT_EQ(host_r.final.data_residuals, static_cast<int>(pairs.size()));
  // Bad pairs are argument errors.
  std::vector<DataPair> bad = pairs;
  bad[0].vertex = static_cast<int>(key_.vertices.size());
  EXPECT_EQ(solver_->SolveFixedData(bad, corr, options, &dev_w, &dev_r).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::solver
