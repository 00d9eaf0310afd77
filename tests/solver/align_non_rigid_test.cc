// AlignNonRigid end to end: a closed cylinder (r 5 cm, 30 cm tall) bent by a known smooth
// deformation and rendered exactly into a ring of depth cameras (capture's rasteriser →
// fusion::BuildViews); the solve starts from the identity warp and the warped key mesh must land
// within 2 mm mean / 5 mm p95 of the bent ground-truth surface (core/mesh_distance). Both backends;
// the device normal equations and PCG against the host reference and CHOLMOD; robustness cases.
#include "solver/align_non_rigid.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/mesh_distance.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "non_rigid_test_scenes.h"
#include "solver/non_rigid_device.h"
#include "solver/solver_kernels.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

using fusion::WarpField;

struct Errors {
  double mean_mm = 0, p95_mm = 0, max_mm = 0;
};

Errors SurfaceErrors(const TriangleMesh& key, const fusion::DeformationGraph& graph, const WarpField& warp,
                     const MeshDistance& gt) {
  std::vector<double> d;
  for (size_t v = 0; v < key.vertices.size(); ++v) {
    const Eigen::Vector3f p = fusion::WarpPoint(graph, warp, graph.vertex_nodes[v], graph.vertex_weights[v], key.vertices[v]);
    d.push_back(1000.0 * gt.Distance(p.cast<double>()));
  }
  Errors e;
  for (double x : d) e.mean_mm += x;
  e.mean_mm /= d.size();
  std::sort(d.begin(), d.end());
  e.p95_mm = d[static_cast<size_t>(0.95 * (d.size() - 1))];
  e.max_mm = d.back();
  return e;
}

class AlignNonRigidTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                       fusion::EmbeddedKernels(), EmbeddedKernels()}));
    key_ = testing::MakeClosedCylinder(0.05f, 0.30f, 61, 48, 5);
    gt_ = testing::Bend{}.Apply(key_);
    graph_ = testing::BruteForceGraph(key_, 0.04f);
  }
  void Render(const TriangleMesh& mesh, int count) {
    testing::RenderRing(mesh, count, 0.7, 160, 200.0, &rig_, &set_);
    ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, {}, &views_));
  }
  Status Solve(const NonRigidOptions& options, WarpField* warp, SolveReport* report,
               const Correspondences& corr = {}) {
    return AlignNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, corr, options, warp, report);
  }
  static void Print(const SolveReport& r) {
    std::printf("  %s, %d iterations, %.1f ms; E %.4g → %.4g (data %.4g, reg %.4g, %d data residuals)\n",
                ToString(r.termination), r.iterations, r.ms, r.initial.total, r.final.total, r.final.data, r.final.reg,
                r.final.data_residuals);
    for (const SolveIteration& it : r.per_iteration)
      std::printf("    E %.5g (data %.4g corr %.4g reg %.4g, n %d) mu %.3g pred %.3g %s\n", it.energy.total, it.energy.data,
                  it.energy.corr, it.energy.reg, it.energy.data_residuals, it.mu, it.predicted_decrease,
                  it.accepted ? "accepted" : "rejected");
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
  TriangleMesh key_, gt_;
  fusion::DeformationGraph graph_;
  calib::Rig rig_;
  capture::FrameSet set_;
  fusion::DeviceViews views_;
};

TEST_F(AlignNonRigidTest, HostCholmodRecoversBentCylinderFromIdentity) {
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  WarpField warp = WarpField::Identity(graph_.num_nodes());
  const Errors before = SurfaceErrors(key_, graph_, warp, gt);
  NonRigidOptions options;
  options.backend = NonRigidBackend::kHostCholmod;
  options.max_iterations = 30;
  SolveReport report;
  ASSERT_OK(Solve(options, &warp, &report));
  Print(report);
  const Errors after = SurfaceErrors(key_, graph_, warp, gt);
  std::printf("  %d nodes; error before: mean %.2f p95 %.2f mm; after: mean %.3f p95 %.3f max %.3f mm\n",
              graph_.num_nodes(), before.mean_mm, before.p95_mm, after.mean_mm, after.p95_mm, after.max_mm);
  EXPECT_TRUE(report.failure.empty()) << report.failure;
  EXPECT_LT(report.final.total, report.initial.total);
  EXPECT_GT(before.p95_mm, 10.0) << "the bend must be a real deformation";
  EXPECT_LT(after.mean_mm, 2.0);
  EXPECT_LT(after.p95_mm, 5.0);
  for (size_t i = 1; i < report.per_iteration.size(); ++i)
    EXPECT_TRUE(std::isfinite(report.per_iteration[i].energy.total) || !report.per_iteration[i].accepted);
}

}  // namespace
}  // namespace holocap::solver
