// AlignNonRigid end to end: a closed cylinder (r 5 cm, 30 cm tall) bent by a known smooth
// deformation and rendered exactly into a ring of depth cameras (capture's rasteriser →
// fusion::BuildViews); the solve starts from the identity warp and the warped key mesh must land
// within 2 mm mean / 5 mm p95 of the bent ground-truth surface (core/mesh_distance). Both backends;
// the device normal equations and PCG against the host reference and CHOLMOD; robustness cases.
#include "solver/align_non_rigid.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCore>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <utility>

#include "core/mesh_distance.h"
#include "core/se3.h"
#include "solver/sparse_cholesky.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "non_rigid_test_scenes.h"
#include "solver/build_graph.h"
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

// Relative Frobenius difference of the device's JᵀJ blocks and Jᵀr from the host's.
std::pair<double, double> RelativeDifference(const DeviceNormalEquations& dev, const std::vector<Matrix6d>& host_h,
                                             const Eigen::VectorXd& host_g) {
  double dh = 0, nh = 0;
  for (size_t b = 0; b < host_h.size(); ++b) {
    dh += (dev.jtj[b] - host_h[b]).squaredNorm();
    nh += host_h[b].squaredNorm();
  }
  return {std::sqrt(dh / nh), (dev.jtr - host_g).norm() / host_g.norm()};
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
  // The host problem AlignNonRigid builds, with the views downloaded.
  void MakeProblem(const WarpField& start, const Correspondences& corr, const NonRigidOptions& options,
                   NonRigidProblem* problem, BlockSparseStructure* structure) {
    ASSERT_OK_AND_ASSIGN(*structure, BuildBlockSparseStructure(graph_));
    problem->graph = &graph_;
    problem->vertices = key_.vertices;
    problem->normals = key_.normals;
    problem->correspondences = corr;
    problem->edge_weights = RegularizerEdgeWeights(graph_, *structure, start, options.reg_sigma_m);
    problem->options = options;
    ASSERT_OK_AND_ASSIGN(problem->views, DownloadViews(registry_->context(), views_, options.data_level,
                                                       /*with_color=*/true, /*with_silhouette=*/true));
  }
  // A warp part of the way to the bend, with per-node noise, and correspondences near the truth.
  WarpField PartialBend(double fraction, uint32_t seed) const {
    std::mt19937 prng(seed);
    std::normal_distribution<float> nd(0.0f, 1.0f);
    testing::Bend bend;
    bend.kappa *= fraction;
    WarpField w = WarpField::Identity(graph_.num_nodes());
    for (int k = 0; k < graph_.num_nodes(); ++k) {
      const Eigen::Vector3d g = graph_.node_positions[k].cast<double>();
      const Eigen::Vector3d noise(0.05 * nd(prng), 0.05 * nd(prng), 0.05 * nd(prng));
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
      // Mostly near the truth, every fifth an outlier beyond τ = 20 cm.
      const Eigen::Vector3f off = (i % 5 == 0) ? Eigen::Vector3f(0.3f, 0, 0) : Eigen::Vector3f(0.003f, -0.002f, 0.001f);
      c.push_back({v, gt_.vertices[v] + off, 0.5f + 0.1f * (i % 5)});
    }
    return c;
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

// The device evaluation + bucketed assembly against the host reference (double, per-residual
// accumulation) at a non-trivial warp with all three terms active.
TEST_F(AlignNonRigidTest, DeviceNormalEquationsMatchHostReference) {
  Render(gt_, 6);
  const WarpField warp = PartialBend(0.6, 3);
  const Correspondences corr = SomeCorrespondences(200, 4);
  NonRigidOptions options;
  NonRigidProblem problem;
  BlockSparseStructure structure;
  MakeProblem(WarpField::Identity(graph_.num_nodes()), corr, options, &problem, &structure);
  const std::vector<DataPair> pairs = AssociateData(problem, warp);
  const std::vector<ResidualBlock> blocks = BuildResidualBlocks(problem, structure, warp, pairs);
  const TermEnergies host_e = EvaluateEnergies(blocks, static_cast<int>(pairs.size()));
  std::vector<Matrix6d> host_h;
  Eigen::VectorXd host_g;
  ASSERT_OK(AssembleNormalEquations(structure, blocks, &host_h, &host_g));
  EXPECT_GT(pairs.size(), 1000u);
  EXPECT_GT(host_e.corr, 0.0);
  EXPECT_GT(host_e.reg, 0.0);
  // Every work-group size of nr_assemble (0: the device type's default; 64 is the GPU's, 16 the
  // CPU's; 1 and 8 leave fewer work-items than the 36 JᵀJ entries each group writes).
  for (const int group : {0, 1, 8, 16, 64}) {
    SCOPED_TRACE(::testing::Message() << "assemble_group " << group);
    problem.options.assemble_group = group;
    ASSERT_OK(problem.options.Validate());
    ASSERT_OK_AND_ASSIGN(DeviceNormalEquations dev, AssembleNormalEquationsOnDevice(*registry_, problem, structure, views_, warp));
    const auto [rel_h, rel_g] = RelativeDifference(dev, host_h, host_g);
    std::printf("  group %d: %d blocks, %zu data pairs; relative difference JᵀJ %.2e, Jᵀr %.2e; E host %.6g device %.6g\n",
                group, structure.num_blocks(), pairs.size(), rel_h, rel_g, host_e.total, dev.energy.total);
    EXPECT_EQ(dev.energy.data_residuals, static_cast<int>(pairs.size()));
    EXPECT_LT(rel_h, 1e-4);
    EXPECT_LT(rel_g, 1e-4);
    EXPECT_NEAR(dev.energy.data, host_e.data, 1e-4 * host_e.data);
    EXPECT_NEAR(dev.energy.corr, host_e.corr, 1e-4 * host_e.corr);
    EXPECT_NEAR(dev.energy.reg, host_e.reg, 1e-4 * host_e.reg);
  }
  for (const int bad : {-1, 3, 48, 512}) {
    problem.options.assemble_group = bad;
    const Status s = problem.options.Validate();
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(s.message().find("assemble_group"), std::string::npos) << s.message();
  }
}

// E_hull's images: the device's integer box filter gives the host reference's bits, and the field
// is 0 on the observed surface and near 1 well outside it.
TEST_F(AlignNonRigidTest, HullFieldsMatchTheHostReferenceAndBoundTheSurface) {
  Render(gt_, 6);
  NonRigidOptions options;
  DeviceHullFields dev;
  ASSERT_OK(BuildDeviceHullFields(*registry_, views_, options.data_level, options.hull_radius_px, &dev));
  ASSERT_OK_AND_ASSIGN(std::vector<HostView> host_views,
                       DownloadViews(registry_->context(), views_, options.data_level, false, true));
  const std::vector<HostHullView> host = ComputeHullFields(host_views, options.hull_radius_px);
  ASSERT_EQ(dev.num_views, 6);
  ASSERT_EQ(host.size(), 6u);
  ASSERT_OK_AND_ASSIGN(std::vector<cl_float2> texels, dev.texels.Download(registry_->context()));
  size_t at = 0, background = 0, inside = 0, differ = 0;
  for (const HostHullView& hv : host)
    for (const Eigen::Vector2f& t : hv.texels) {
      const cl_float2 d = texels[at++];
      differ += d.s[0] != t.x() || d.s[1] != t.y();
      background += t.x() == 1.0f;
      inside += t.x() == 0.0f;
    }
  std::printf("  %zu texels: %zu fully background, %zu fully foreground, %zu differ from the host\n", at, background,
              inside, differ);
  EXPECT_EQ(differ, 0u);
  EXPECT_GT(background, at / 2);
  EXPECT_GT(inside, 200u);  // the cylinder is ~28 px wide, the filter ±12 px
  // On the rendered (bent) surface H is 0 almost everywhere (silhouette edges aside); 8 cm out
  // along the normal it is near 1, and 1 cm out its gradient points away from the surface.
  int zero = 0, high = 0, outward = 0;
  for (size_t v = 0; v < gt_.vertices.size(); ++v) {
    const Eigen::Vector3f& p = gt_.vertices[v];
    const Eigen::Vector3f& n = gt_.normals[v];
    zero += HullValue(host, p, options) < 0.05f;
    high += HullValue(host, p + 0.08f * n, options) > 0.9f;
    outward += HullGradient(host, p + 0.01f * n, options).dot(n) > 0.0f;
  }
  const double nv = static_cast<double>(gt_.vertices.size());
  {
    std::vector<float> hs;
    for (size_t v = 0; v < gt_.vertices.size(); ++v) hs.push_back(HullValue(host, gt_.vertices[v], options));
    std::sort(hs.begin(), hs.end());
    std::printf("  H on the surface: p50 %.4f p85 %.4f p95 %.4f p99 %.4f max %.4f\n", hs[hs.size() / 2],
                hs[hs.size() * 85 / 100], hs[hs.size() * 95 / 100], hs[hs.size() * 99 / 100], hs.back());
  }
  std::printf("  of %zu surface vertices: H < 0.05 at %.1f %%, H > 0.9 8 cm out at %.1f %%, ∇H outward 1 cm out at "
              "%.1f %%\n", gt_.vertices.size(), 100 * zero / nv, 100 * high / nv, 100 * outward / nv);
  EXPECT_GT(zero, 0.97 * nv);
  EXPECT_GT(high, 0.9 * nv);
  EXPECT_GT(outward, 0.9 * nv);
}

// Missing returns on the subject (dropouts, grazing incidence) are not background: with each
// frame's foreground mask the hull ignores them; from depth alone it carves the surface there.
TEST_F(AlignNonRigidTest, HullUsesTheMaskNotMissingDepth) {
  testing::RenderRing(gt_, 6, 0.7, 160, 200.0, &rig_, &set_);
  for (capture::Frame& f : set_.frames) {
    f.mask = Mask(f.depth.width(), f.depth.height(), 0);
    for (size_t i = 0; i < f.mask.size(); ++i) f.mask.pixels()[i] = f.depth.counts.pixels()[i] != 0 ? 255 : 0;
    // Drop every other column of returns on the subject's left half, as grazing incidence does.
    for (int y = 0; y < f.depth.height(); ++y) {
      int first = -1, last = -1;
      for (int x = 0; x < f.depth.width(); ++x)
        if (f.mask.at(x, y) != 0) {
          if (first < 0) first = x;
          last = x;
        }
      for (int x = first; first >= 0 && x < (first + last) / 2; x += 2) f.depth.counts.at(x, y) = 0;
    }
  }
  NonRigidOptions options;
  double high[2] = {0, 0};
  for (const bool masks : {true, false}) {
    fusion::BuildViewsOptions vo;
    vo.use_masks = masks;
    ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, vo, &views_));
    ASSERT_OK_AND_ASSIGN(std::vector<HostView> hv,
                         DownloadViews(registry_->context(), views_, options.data_level, false, true));
    const std::vector<HostHullView> host = ComputeHullFields(hv, options.hull_radius_px);
    DeviceHullFields dev;
    ASSERT_OK(BuildDeviceHullFields(*registry_, views_, options.data_level, options.hull_radius_px, &dev));
    ASSERT_OK_AND_ASSIGN(std::vector<cl_float2> texels, dev.texels.Download(registry_->context()));
    size_t at = 0, differ = 0;
    for (const HostHullView& v : host)
      for (const Eigen::Vector2f& t : v.texels) {
        differ += texels[at].s[0] != t.x() || texels[at].s[1] != t.y();
        ++at;
      }
    EXPECT_EQ(differ, 0u) << (masks ? "with" : "without") << " masks";
    int n = 0;
    for (const Eigen::Vector3f& p : gt_.vertices) n += HullValue(host, p, options) > 0.05f;
    high[masks ? 0 : 1] = static_cast<double>(n) / gt_.vertices.size();
  }
  std::printf("  surface vertices with H > 0.05: %.1f %% with the masks, %.1f %% from depth alone\n", 100 * high[0],
              100 * high[1]);
  EXPECT_LT(high[0], 0.01);
  EXPECT_GT(high[1], 0.1);
}

// With E_hull on, at a warp that leaves part of the key off the data (the straight cylinder against
// the bent views): the device's JᵀJ, Jᵀr and energies against the host reference.
TEST_F(AlignNonRigidTest, DeviceHullTermMatchesHostReference) {
  Render(gt_, 6);
  const WarpField warp = WarpField::Identity(graph_.num_nodes());
  NonRigidOptions options;
  options.hull_weight = 39.0f;
  NonRigidProblem problem;
  BlockSparseStructure structure;
  MakeProblem(warp, {}, options, &problem, &structure);
  problem.hull = ComputeHullFields(problem.views, options.hull_radius_px);
  const std::vector<DataPair> pairs = AssociateData(problem, warp);
  const std::vector<ResidualBlock> blocks = BuildResidualBlocks(problem, structure, warp, pairs);
  const TermEnergies host_e = EvaluateEnergies(blocks, static_cast<int>(pairs.size()));
  const int hull_blocks = static_cast<int>(
      std::count_if(blocks.begin(), blocks.end(), [](const ResidualBlock& b) { return b.term == Term::kHull; }));
  std::vector<Matrix6d> host_h;
  Eigen::VectorXd host_g;
  ASSERT_OK(AssembleNormalEquations(structure, blocks, &host_h, &host_g));
  DeviceHullFields fields;
  ASSERT_OK(BuildDeviceHullFields(*registry_, views_, options.data_level, options.hull_radius_px, &fields));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<NonRigidDevice> device, NonRigidDevice::Create(*registry_, problem, structure));
  ASSERT_OK_AND_ASSIGN(DeviceNormalEquations dev, device->Assemble(problem, &views_, nullptr, warp, &fields));
  const auto [rel_h, rel_g] = RelativeDifference(dev, host_h, host_g);
  std::printf("  %zu data pairs, %d hull residuals; E_hull host %.6g device %.6g; relative difference JᵀJ %.2e, "
              "Jᵀr %.2e\n", pairs.size(), hull_blocks, host_e.hull, dev.energy.hull, rel_h, rel_g);
  EXPECT_GT(hull_blocks, 50);
  EXPECT_GT(host_e.hull, 0.0);
  EXPECT_NEAR(dev.energy.hull, host_e.hull, 1e-4 * host_e.hull);
  EXPECT_NEAR(dev.energy.total, host_e.total, 1e-4 * host_e.total);
  EXPECT_LT(rel_h, 1e-4);
  EXPECT_LT(rel_g, 1e-4);
  // Without the images, or at weight 0, the device adds nothing.
  problem.options.hull_weight = 0.0f;
  ASSERT_OK_AND_ASSIGN(DeviceNormalEquations off, device->Assemble(problem, &views_, nullptr, warp, &fields));
  EXPECT_EQ(off.energy.hull, 0.0);
}

// E_color on: the rendered views get a striped colour image, the key vertices luminances; the
// device's JᵀJ, Jᵀr and energies against the host reference at a non-trivial warp.
TEST_F(AlignNonRigidTest, DeviceColorTermMatchesHostReference) {
  testing::RenderRing(gt_, 6, 0.7, 160, 200.0, &rig_, &set_);
  for (capture::Frame& f : set_.frames) {
    f.color = ColorImage(f.depth.width(), f.depth.height());
    for (int y = 0; y < f.color.height(); ++y)
      for (int x = 0; x < f.color.width(); ++x) {
        const uint8_t g = static_cast<uint8_t>(128 + 100 * std::sin(x / 3.0) * std::cos(y / 5.0));
        f.color.at(x, y) = {g, static_cast<uint8_t>(255 - g), g};
      }
  }
  ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, {}, &views_));
  const WarpField warp = PartialBend(0.6, 3);
  NonRigidOptions options;
  options.color_weight = 3.9f;
  NonRigidProblem problem;
  BlockSparseStructure structure;
  MakeProblem(WarpField::Identity(graph_.num_nodes()), {}, options, &problem, &structure);
  problem.intensities.resize(key_.vertices.size());
  for (size_t v = 0; v < key_.vertices.size(); ++v) problem.intensities[v] = 0.5f + 0.3f * std::sin(0.7f * v);
  const std::vector<DataPair> pairs = AssociateData(problem, warp);
  const std::vector<ResidualBlock> blocks = BuildResidualBlocks(problem, structure, warp, pairs);
  const TermEnergies host_e = EvaluateEnergies(blocks, static_cast<int>(pairs.size()));
  const int color_blocks = static_cast<int>(
      std::count_if(blocks.begin(), blocks.end(), [](const ResidualBlock& b) { return b.term == Term::kColor; }));
  std::vector<Matrix6d> host_h;
  Eigen::VectorXd host_g;
  ASSERT_OK(AssembleNormalEquations(structure, blocks, &host_h, &host_g));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<NonRigidDevice> device, NonRigidDevice::Create(*registry_, problem, structure));
  ASSERT_OK_AND_ASSIGN(DeviceNormalEquations dev, device->Assemble(problem, &views_, nullptr, warp));
  const auto [rel_h, rel_g] = RelativeDifference(dev, host_h, host_g);
  std::printf("  %zu data pairs, %d colour residuals; E_color host %.6g device %.6g; relative difference JᵀJ %.2e, "
              "Jᵀr %.2e\n", pairs.size(), color_blocks, host_e.color, dev.energy.color, rel_h, rel_g);
  EXPECT_GT(color_blocks, static_cast<int>(pairs.size()) / 2);
  EXPECT_GT(host_e.color, 0.0);
  EXPECT_NEAR(dev.energy.color, host_e.color, 1e-4 * host_e.color);
  EXPECT_NEAR(dev.energy.total, host_e.total, 1e-4 * host_e.total);
  EXPECT_LT(rel_h, 1e-4);
  EXPECT_LT(rel_g, 1e-4);
  // The colour blocks' gradient against central differences of the luminance along the view ray's
  // image motion is covered by the host Jacobian tests; here: without luminances, no E_color.
  NonRigidProblem plain = problem;
  plain.intensities.clear();
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<NonRigidDevice> plain_device, NonRigidDevice::Create(*registry_, plain, structure));
  ASSERT_OK_AND_ASSIGN(DeviceNormalEquations off, plain_device->Assemble(plain, &views_, nullptr, warp));
  EXPECT_EQ(off.energy.color, 0.0);
}

// The device block-Jacobi PCG against CHOLMOD on (H + μD)x = −g, H from the cylinder problem and a
// damping that makes it well conditioned.
TEST_F(AlignNonRigidTest, DevicePcgMatchesCholmodOnAWellConditionedSystem) {
  Render(gt_, 6);
  const WarpField warp = PartialBend(0.5, 5);
  NonRigidOptions options;
  NonRigidProblem problem;
  BlockSparseStructure structure;
  MakeProblem(WarpField::Identity(graph_.num_nodes()), {}, options, &problem, &structure);
  const std::vector<ResidualBlock> blocks = BuildResidualBlocks(problem, structure, warp, AssociateData(problem, warp));
  std::vector<Matrix6d> h;
  Eigen::VectorXd g;
  ASSERT_OK(AssembleNormalEquations(structure, blocks, &h, &g));
  const double mu = 0.1;
  // Dense reference of H + μD (D = the mean diagonal per slot, §6) by CHOLMOD.
  Vector6d d = Vector6d::Zero();
  for (int k = 0; k < structure.num_nodes; ++k) d += h[k].diagonal();
  d /= structure.num_nodes;
  const int n = 6 * structure.num_nodes;
  Eigen::MatrixXd full = Eigen::MatrixXd::Zero(n, n);
  for (int b = 0; b < structure.num_blocks(); ++b) {
    const int r = structure.block_row[b], c = structure.block_col[b];
    full.block(6 * r, 6 * c, 6, 6) = h[b];
    if (r != c) full.block(6 * c, 6 * r, 6, 6) = h[b].transpose();
  }
  for (int i = 0; i < n; ++i) full(i, i) += mu * d(i % 6);
  const Eigen::MatrixXd full_upper = full.triangularView<Eigen::Upper>();
  Eigen::SparseMatrix<double> upper = full_upper.sparseView();
  upper.makeCompressed();
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SparseCholesky> chol, SparseCholesky::Create());
  ASSERT_OK(chol->Analyze(upper));
  ASSERT_EQ(chol->Factorize(upper).termination, CholeskyTermination::kSuccess);
  Eigen::VectorXd ref;
  ASSERT_EQ(chol->Solve(-g, &ref).termination, CholeskyTermination::kSuccess);
  const Eigen::VectorXd ev = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(full).eigenvalues();
  ASSERT_OK_AND_ASSIGN(Eigen::VectorXd x, SolvePcgOnDevice(*registry_, structure, h, g, mu, 150));
  ASSERT_OK_AND_ASSIGN(Eigen::VectorXd x10, SolvePcgOnDevice(*registry_, structure, h, g, mu, 10));
  // The single-work-group loop (pcg_fused) computes the same floats in the same order.
  ASSERT_OK_AND_ASSIGN(Eigen::VectorXd xf, SolvePcgOnDevice(*registry_, structure, h, g, mu, 150, /*fused=*/true));
  ASSERT_OK_AND_ASSIGN(Eigen::VectorXd xf10, SolvePcgOnDevice(*registry_, structure, h, g, mu, 10, /*fused=*/true));
  EXPECT_EQ((xf - x).cwiseAbs().maxCoeff(), 0.0) << "fused PCG(150) differs from the 6-launch loop";
  EXPECT_EQ((xf10 - x10).cwiseAbs().maxCoeff(), 0.0) << "fused PCG(10) differs from the 6-launch loop";
  const double rel = (x - ref).norm() / ref.norm();
  // 10 iterations (the LM default) already reduce the quadratic model substantially.
  auto model = [&](const Eigen::VectorXd& y) { return g.dot(y) + 0.5 * y.dot(full * y); };
  std::printf("  n = %d, condition %.3g; PCG(150) vs CHOLMOD %.2e; model: PCG(10) %.6g, exact %.6g\n", n,
              ev.maxCoeff() / ev.minCoeff(), rel, model(x10), model(ref));
  EXPECT_LT(rel, 1e-3);
  EXPECT_LT(model(x10), 0.9 * model(ref));  // both negative: at least 90 % of the optimal decrease
}

TEST_F(AlignNonRigidTest, DevicePcgRecoversBentCylinderFromIdentity) {
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  WarpField warp = WarpField::Identity(graph_.num_nodes());
  NonRigidOptions options;
  options.backend = NonRigidBackend::kDevicePcg;
  options.max_iterations = 30;
  SolveReport report;
  ASSERT_OK(Solve(options, &warp, &report));
  Print(report);
  const Errors after = SurfaceErrors(key_, graph_, warp, gt);
  std::printf("  device: mean %.3f p95 %.3f max %.3f mm\n", after.mean_mm, after.p95_mm, after.max_mm);
  EXPECT_TRUE(report.failure.empty()) << report.failure;
  EXPECT_LT(report.final.total, 0.2 * report.initial.total);
  EXPECT_LT(after.mean_mm, 2.0);
  EXPECT_LT(after.p95_mm, 5.0);
}

constexpr NonRigidBackend kBackends[] = {NonRigidBackend::kHostCholmod, NonRigidBackend::kDevicePcg};
const char* Name(NonRigidBackend b) { return b == NonRigidBackend::kHostCholmod ? "host" : "device"; }

bool SameWarp(const WarpField& a, const WarpField& b) {
  for (int k = 0; k < a.num_nodes(); ++k)
    if (a.node_rotations[k] != b.node_rotations[k] || a.node_translations[k] != b.node_translations[k]) return false;
  return true;
}

TEST_F(AlignNonRigidTest, EmptyInputsGiveFailedReportsNotCrashes) {
  Render(gt_, 2);
  for (NonRigidBackend backend : kBackends) {
    NonRigidOptions options;
    options.backend = backend;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    SolveReport report;
    ASSERT_OK(AlignNonRigid(*registry_, {}, {}, graph_, views_, {}, options, &warp, &report));
    EXPECT_FALSE(report.converged);
    EXPECT_NE(report.failure.find("no vertices"), std::string::npos) << report.failure;
    fusion::DeformationGraph empty;
    WarpField none = WarpField::Identity(0);
    ASSERT_OK(AlignNonRigid(*registry_, key_.vertices, key_.normals, empty, views_, {}, options, &none, &report));
    EXPECT_FALSE(report.converged);
    EXPECT_NE(report.failure.find("no nodes"), std::string::npos) << report.failure;
    ASSERT_OK(AlignNonRigid(*registry_, key_.vertices, key_.normals, graph_, fusion::DeviceViews{}, {}, options, &warp,
                            &report));
    EXPECT_FALSE(report.converged);
    EXPECT_NE(report.failure.find("no views"), std::string::npos) << report.failure;
    EXPECT_TRUE(SameWarp(warp, WarpField::Identity(graph_.num_nodes())));
    // Inconsistent inputs are errors naming the field.
    WarpField wrong = WarpField::Identity(3);
    EXPECT_EQ(Solve(options, &wrong, &report).code(), StatusCode::kInvalidArgument);
    Correspondences bad = {{static_cast<int32_t>(key_.vertices.size()), Eigen::Vector3f::Zero(), 1.0f}};
    EXPECT_EQ(Solve(options, &warp, &report, bad).code(), StatusCode::kInvalidArgument);
    NonRigidOptions bad_options = options;
    bad_options.color_weight = -1.0f;
    EXPECT_EQ(Solve(bad_options, &warp, &report).code(), StatusCode::kInvalidArgument);
    bad_options = options;
    bad_options.color_tau = 0.0f;
    EXPECT_EQ(Solve(bad_options, &warp, &report).code(), StatusCode::kInvalidArgument);
    bad_options = options;
    bad_options.hull_weight = -1.0f;
    EXPECT_EQ(Solve(bad_options, &warp, &report).code(), StatusCode::kInvalidArgument);
    bad_options = options;
    bad_options.hull_radius_px = 8;  // (2r+1)⁶ would no longer be exact in float
    EXPECT_EQ(Solve(bad_options, &warp, &report).code(), StatusCode::kInvalidArgument);
  }
}

TEST_F(AlignNonRigidTest, NoForegroundPixelsGiveAFailedReport) {
  Render(gt_, 3);
  for (capture::Frame& f : set_.frames) f.depth.counts = Image<uint16_t>(f.depth.counts.width(), f.depth.counts.height());
  ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, {}, &views_));
  for (NonRigidBackend backend : kBackends) {
    NonRigidOptions options;
    options.backend = backend;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    SolveReport report;
    ASSERT_OK(Solve(options, &warp, &report));
    EXPECT_FALSE(report.converged) << Name(backend);
    EXPECT_EQ(report.termination, SolveTermination::kNotRun) << Name(backend);
    EXPECT_NE(report.failure.find("no data residual"), std::string::npos) << report.failure;
    EXPECT_EQ(report.initial.data_residuals, 0);
    EXPECT_TRUE(SameWarp(warp, WarpField::Identity(graph_.num_nodes())));
  }
}

// NaN in the data maps (a corrupt upload): all-NaN views fail cleanly; half-NaN views still solve
// from the finite half.
TEST_F(AlignNonRigidTest, NanDepthIsIgnoredOrGivesAFailedReport) {
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  const float nan = std::numeric_limits<float>::quiet_NaN();
  auto poison = [&](bool all) {
    for (fusion::DeviceView& view : views_.views) {
      fusion::ViewLevel& l = view.levels[0];
      ASSERT_OK_AND_ASSIGN(std::vector<cl::Float4> v, l.vertex.Download(registry_->context()));
      for (size_t i = 0; i < v.size(); ++i)
        if (all || (i / l.width) % 2 == 0) v[i] = {nan, nan, nan, 1.0f};
      ASSERT_OK(l.vertex.Write(registry_->context(), v));
    }
  };
  poison(false);
  for (NonRigidBackend backend : kBackends) {
    NonRigidOptions options;
    options.backend = backend;
    options.max_iterations = 30;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    SolveReport report;
    ASSERT_OK(Solve(options, &warp, &report));
    const Errors e = SurfaceErrors(key_, graph_, warp, gt);
    std::printf("  %s, half NaN rows: %s, mean %.3f p95 %.3f mm\n", Name(backend), ToString(report.termination), e.mean_mm,
                e.p95_mm);
    EXPECT_TRUE(report.failure.empty()) << report.failure;
    EXPECT_TRUE(std::isfinite(report.final.total));
    EXPECT_LT(e.mean_mm, 2.0) << Name(backend);
  }
  poison(true);
  for (NonRigidBackend backend : kBackends) {
    NonRigidOptions options;
    options.backend = backend;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    SolveReport report;
    ASSERT_OK(Solve(options, &warp, &report));
    EXPECT_FALSE(report.converged) << Name(backend);
    EXPECT_NE(report.failure.find("no data residual"), std::string::npos) << report.failure;
    EXPECT_TRUE(SameWarp(warp, WarpField::Identity(graph_.num_nodes())));
  }
}

// One view sees half the cylinder: the solve runs, stays finite (rotations stay rotations) and
// lowers the energy by more than half.
TEST_F(AlignNonRigidTest, SingleViewSolvesWhatItSees) {
  Render(gt_, 1);
  ASSERT_EQ(views_.views.size(), 1u);
  for (NonRigidBackend backend : kBackends) {
    NonRigidOptions options;
    options.backend = backend;
    options.max_iterations = 15;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    SolveReport report;
    ASSERT_OK(Solve(options, &warp, &report));
    Print(report);
    EXPECT_TRUE(report.failure.empty()) << report.failure;
    EXPECT_GT(report.initial.data_residuals, 500);
    EXPECT_LT(report.final.total, 0.5 * report.initial.total) << Name(backend);
    for (int k = 0; k < warp.num_nodes(); ++k) {
      ASSERT_TRUE(warp.node_rotations[k].allFinite() && warp.node_translations[k].allFinite());
      EXPECT_NEAR(warp.node_rotations[k].determinant(), 1.0f, 1e-3f);
    }
  }
}

TEST_F(AlignNonRigidTest, OneNodeGraphGivesAFailedReport) {
  Render(gt_, 2);
  fusion::DeformationGraph one;
  one.node_positions = {graph_.node_positions[0]};
  one.node_normals = {graph_.node_normals[0]};
  one.node_vertex = {graph_.node_vertex[0]};
  one.edge_offsets = {0, 0};
  one.vertex_nodes.assign(key_.vertices.size(), {0, -1, -1, -1});
  one.vertex_weights.assign(key_.vertices.size(), {1.0f, 0, 0, 0});
  for (NonRigidBackend backend : kBackends) {
    NonRigidOptions options;
    options.backend = backend;
    WarpField warp = WarpField::Identity(1);
    SolveReport report;
    ASSERT_OK(AlignNonRigid(*registry_, key_.vertices, key_.normals, one, views_, {}, options, &warp, &report));
    EXPECT_FALSE(report.converged);
    EXPECT_NE(report.failure.find("1 node"), std::string::npos) << report.failure;
    EXPECT_TRUE(SameWarp(warp, WarpField::Identity(1)));
  }
}

// Correspondences alone (no depth): every key vertex paired with its bent position, 10 % replaced
// by outliers 30 cm away (beyond τ_c = 20 cm, so φ ignores them). The robust point-to-point term
// plus ARAP must land the mesh on the bent surface.
TEST_F(AlignNonRigidTest, CorrespondencesAloneRecoverTheBendDespiteOutliers) {
  Render(gt_, 2);
  for (capture::Frame& f : set_.frames) f.depth.counts = Image<uint16_t>(f.depth.counts.width(), f.depth.counts.height());
  ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, {}, &views_));
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  Correspondences corr;
  for (size_t v = 0; v < key_.vertices.size(); v += 3) {
    const bool outlier = (v / 3) % 10 == 0;
    corr.push_back({static_cast<int32_t>(v), gt_.vertices[v] + (outlier ? Eigen::Vector3f(0, 0, 0.3f) : Eigen::Vector3f::Zero()),
                    1.0f});
  }
  for (NonRigidBackend backend : kBackends) {
    NonRigidOptions options;
    options.backend = backend;
    options.max_iterations = 20;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    SolveReport report;
    ASSERT_OK(Solve(options, &warp, &report, corr));
    const Errors e = SurfaceErrors(key_, graph_, warp, gt);
    std::printf("  %s: %s after %d iterations, E %.4g → %.4g; mean %.3f p95 %.3f mm\n", Name(backend),
                ToString(report.termination), report.iterations, report.initial.total, report.final.total, e.mean_mm,
                e.p95_mm);
    EXPECT_TRUE(report.failure.empty()) << report.failure;
    EXPECT_GT(report.final.corr, 0.0);
    EXPECT_LT(e.mean_mm, 2.0) << Name(backend);
    EXPECT_LT(e.p95_mm, 5.0) << Name(backend);
  }
}

// The same recovery with the graph from solver::BuildDeformationGraph (exact medoids, its own
// skinning) instead of the test's brute-force graph.
TEST_F(AlignNonRigidTest, DevicePcgRecoversBentCylinderWithBuildDeformationGraph) {
  ASSERT_OK_AND_ASSIGN(graph_, BuildDeformationGraph(key_));
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  WarpField warp = WarpField::Identity(graph_.num_nodes());
  NonRigidOptions options;
  options.max_iterations = 30;
  SolveReport report;
  ASSERT_OK(Solve(options, &warp, &report));
  const Errors after = SurfaceErrors(key_, graph_, warp, gt);
  std::printf("  %d nodes: %s after %d iterations; mean %.3f p95 %.3f mm\n", graph_.num_nodes(),
              ToString(report.termination), report.iterations, after.mean_mm, after.p95_mm);
  EXPECT_TRUE(report.failure.empty()) << report.failure;
  EXPECT_LT(after.mean_mm, 2.0);
  EXPECT_LT(after.p95_mm, 5.0);
}

}  // namespace
}  // namespace holocap::solver
