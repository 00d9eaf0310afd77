// TrackNonRigid (forward, backward, final matching; solver/non_rigid_matching.h) and the
// correspondence sources on synthetic scenes rendered exactly into a ring of depth cameras
// (non_rigid_test_scenes.h): the schedule runs as configured and lands the bent cylinder within
// the #5 targets; backward matches agree with the known deformation; reversed backward pairs pull a
// part that separated from its neighbour towards where the data shows it; the data fit counts what
// a brute-force search counts, and the recovery retry is kept only when it fits better.
#include "solver/non_rigid_matching.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>

#include "core/mesh_distance.h"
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

struct Errors {
  double mean_mm = 0, p95_mm = 0;
};

Errors SurfaceErrors(const TriangleMesh& key, const fusion::DeformationGraph& graph, const WarpField& warp,
                     const MeshDistance& gt, int first = 0, int last = -1) {
  if (last < 0) last = static_cast<int>(key.vertices.size());
  std::vector<double> d;
  for (int v = first; v < last; ++v) {
    const Eigen::Vector3f p = fusion::WarpPoint(graph, warp, graph.vertex_nodes[v], graph.vertex_weights[v], key.vertices[v]);
    d.push_back(1000.0 * gt.Distance(p.cast<double>()));
  }
  Errors e;
  for (double x : d) e.mean_mm += x;
  e.mean_mm /= d.size();
  std::sort(d.begin(), d.end());
  e.p95_mm = d[static_cast<size_t>(0.95 * (d.size() - 1))];
  return e;
}

// Two closed cylinders side by side along y (same vertex order as MakeClosedCylinder, the second
// offset by `offset`), as one mesh; `split` is the first vertex of the second.
TriangleMesh TwoCylinders(float r0, float r1, float height, const Eigen::Vector3f& offset, int* split) {
  TriangleMesh a = testing::MakeClosedCylinder(r0, height, 41, 40, 4);
  const TriangleMesh b = testing::MakeClosedCylinder(r1, height * 0.8f, 33, 24, 2);
  *split = static_cast<int>(a.vertices.size());
  for (size_t i = 0; i < b.vertices.size(); ++i) {
    a.vertices.push_back(b.vertices[i] + offset);
    a.normals.push_back(b.normals[i]);
  }
  for (const Eigen::Vector3i& t : b.triangles) a.triangles.push_back(t + Eigen::Vector3i::Constant(*split));
  return a;
}

class MatchingTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                       fusion::EmbeddedKernels(), EmbeddedKernels()}));
  }
  void UseBentCylinder() {
    key_ = testing::MakeClosedCylinder(0.05f, 0.30f, 61, 48, 5);
    gt_ = testing::Bend{}.Apply(key_);
    graph_ = testing::BruteForceGraph(key_, 0.04f);
  }
  void Render(const TriangleMesh& mesh, int count) {
    testing::RenderRing(mesh, count, 0.7, 160, 200.0, &rig_, &set_);
    ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, {}, &views_));
  }
  NonRigidProblem Problem(const MatchingOptions& options) {
    NonRigidProblem p;
    p.graph = &graph_;
    p.vertices = key_.vertices;
    p.normals = key_.normals;
    p.options = options.solve;
    Result<std::vector<HostView>> views = DownloadViews(registry_->context(), views_, options.solve.data_level);
    EXPECT_TRUE(views.ok()) << views.status().ToString();
    if (views.ok()) p.views = *views;
    return p;
  }
  // The bend's warp at the nodes (exact at each node; the ED blend approximates it in between).
  WarpField BendWarp() const {
    testing::Bend bend;
    WarpField w = WarpField::Identity(graph_.num_nodes());
    for (int k = 0; k < graph_.num_nodes(); ++k) {
      const Eigen::Vector3d g = graph_.node_positions[k].cast<double>();
      w.node_rotations[k] = Eigen::AngleAxisd(-bend.kappa * g.y(), Eigen::Vector3d::UnitZ()).toRotationMatrix().cast<float>();
      w.node_translations[k] = (bend.Point(g) - g).cast<float>();
    }
    return w;
  }
  static void Print(const char* label, const MatchingReport& r) {
    std::printf("  %s: rigid %s (%d it, %d inliers); forward %d it (%s), backward %zu passes, final %d it (%s); pairs "
                "source %d, C_f %d, C_b %d on %d vertices; %.0f ms\n",
                label, r.rigid.applied ? "applied" : "skipped", r.rigid.iterations, r.rigid.inliers, r.forward.iterations,
                ToString(r.forward.termination), r.backward.size(), r.final.iterations, ToString(r.final.termination),
                r.source_pairs, r.forward_pairs, r.backward_pairs, r.backward_vertices, r.ms);
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
  TriangleMesh key_, gt_;
  fusion::DeformationGraph graph_;
  calib::Rig rig_;
  capture::FrameSet set_;
  fusion::DeviceViews views_;
};

// The schedule is what runs: at most F forward, B backward passes of one LM iteration each, at
// most FINAL final iterations, their sum in report.iterations; with enough forward iterations the
// bent cylinder lands within the #5 targets.
TEST_F(MatchingTest, ScheduleRunsAndRecoversTheBentCylinder) {
  UseBentCylinder();
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  const Errors before = SurfaceErrors(key_, graph_, WarpField::Identity(graph_.num_nodes()), gt);
  MatchingOptions options;
  options.schedule = {12, 2, 4};
  WarpField warp = WarpField::Identity(graph_.num_nodes());
  MatchingReport report;
  ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, nullptr, options, &warp, &report));
  Print("bent cylinder", report);
  const Errors after = SurfaceErrors(key_, graph_, warp, gt);
  std::printf("  before mean %.2f p95 %.2f mm; after mean %.3f p95 %.3f mm\n", before.mean_mm, before.p95_mm,
              after.mean_mm, after.p95_mm);
  EXPECT_TRUE(report.failure.empty()) << report.failure;
  EXPECT_LE(report.forward.iterations, 12);
  ASSERT_EQ(report.backward.size(), 2u);
  for (const SolveReport& b : report.backward) EXPECT_LE(b.iterations, 1);
  EXPECT_LE(report.final.iterations, 4);
  int sum = report.forward.iterations + report.final.iterations;
  for (const SolveReport& b : report.backward) sum += b.iterations;
  EXPECT_EQ(report.iterations, sum);
  EXPECT_GT(report.forward_pairs, static_cast<int>(key_.vertices.size()) / 2);
  EXPECT_GT(report.backward_pairs, report.data_points / 2);
  EXPECT_LT(after.mean_mm, 2.0);
  EXPECT_LT(after.p95_mm, 5.0);

  // The default 3 + 2 + 2 runs too, and improves on the identity start.
  MatchingOptions defaults;
  warp = WarpField::Identity(graph_.num_nodes());
  ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, nullptr, defaults, &warp, &report));
  Print("3+2+2", report);
  const Errors short_run = SurfaceErrors(key_, graph_, warp, gt);
  std::printf("  3+2+2: mean %.3f p95 %.3f mm\n", short_run.mean_mm, short_run.p95_mm);
  EXPECT_LE(report.forward.iterations, 3);
  EXPECT_EQ(report.backward.size(), 2u);
  EXPECT_LE(report.final.iterations, 2);
  EXPECT_LT(short_run.mean_mm, 0.5 * before.mean_mm);
}

// E_hull on vertices the depth does not reach: the bent cylinder's top 5 cm gives no returns in any
// view (as a dark or specular part would), but the foreground masks still show it. Tracked from
// the identity, the top is then held only by ARAP without the hull term, and also pulled into the
// silhouettes with it.
TEST_F(MatchingTest, HullTermPullsAPartWithoutDepthIntoTheSilhouettes) {
  UseBentCylinder();
  testing::RenderRing(gt_, 6, 0.7, 160, 200.0, &rig_, &set_);
  for (capture::Frame& f : set_.frames) {
    const calib::Sensor& sensor = rig_.sensors[f.sensor_index];
    f.mask = Mask(f.depth.width(), f.depth.height(), 0);
    for (int y = 0; y < f.depth.height(); ++y)
      for (int x = 0; x < f.depth.width(); ++x) {
        uint16_t& c = f.depth.counts.at(x, y);
        if (c == 0) continue;
        f.mask.at(x, y) = 255;
        const double z = c * f.depth.unit_m;
        const Eigen::Vector3d pc((x - sensor.depth.cx) / sensor.depth.fx * z, (y - sensor.depth.cy) / sensor.depth.fy * z, z);
        if ((sensor.world_T_depth * pc).y() > 0.10) c = 0;
      }
  }
  ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, {}, &views_));
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  // The key vertices whose bent position lies in the part without depth.
  TriangleMesh top_key, top_gt;
  std::vector<int> top;
  for (size_t v = 0; v < gt_.vertices.size(); ++v)
    if (gt_.vertices[v].y() > 0.10f) top.push_back(static_cast<int>(v));
  ASSERT_GT(top.size(), 200u);
  auto top_error = [&](const WarpField& w) {
    double sum = 0;
    for (int v : top) {
      const Eigen::Vector3f p = fusion::WarpPoint(graph_, w, graph_.vertex_nodes[v], graph_.vertex_weights[v], key_.vertices[v]);
      sum += 1000.0 * gt.Distance(p.cast<double>());
    }
    return sum / top.size();
  };
  double error[2] = {0, 0};
  for (const float weight : {0.0f, 0.39f}) {
    MatchingOptions options;
    options.schedule = {12, 2, 4};
    options.solve.hull_weight = weight;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    MatchingReport report;
    ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, nullptr, options, &warp, &report));
    ASSERT_TRUE(report.failure.empty()) << report.failure;
    error[weight > 0] = top_error(warp);
    const Errors all = SurfaceErrors(key_, graph_, warp, gt);
    std::printf("  hull_weight %.3f: top (no depth) mean %.2f mm; all mean %.3f p95 %.3f mm; final E_hull %.4g\n", weight,
                error[weight > 0], all.mean_mm, all.p95_mm, report.final.final.hull);
    if (weight > 0) EXPECT_GT(report.forward.initial.hull, 0.0);
    else EXPECT_EQ(report.forward.initial.hull, 0.0);
  }
  EXPECT_LT(error[1], 0.8 * error[0]);
}

// At the bend's own warp, every backward match is a key vertex whose true (bent) position is next
// to the data point — the nearest bent vertex in most cases — and the reversed targets (means of
// the claiming data points) lie within a few millimetres of the bent vertices.
TEST_F(MatchingTest, BackwardMatchesAgreeWithTheKnownDeformation) {
  UseBentCylinder();
  Render(gt_, 6);
  MatchingOptions options;
  const NonRigidProblem problem = Problem(options);
  ASSERT_FALSE(problem.views.empty());
  const DataCloud data = ExtractDataCloud(problem.views, options.data_stride_px);
  ASSERT_GT(data.size(), 2000);
  const BackwardMatches m = MatchBackward(problem, BendWarp(), data, options);
  ASSERT_EQ(m.vertex.size(), static_cast<size_t>(data.size()));
  EXPECT_GT(m.matched, 0.9 * data.size());
  // Brute-force nearest bent GT vertex (the truth's image of each key vertex).
  int same = 0, matched = 0;
  double worst = 0;
  for (int i = 0; i < data.size(); ++i) {
    if (m.vertex[i] < 0) continue;
    ++matched;
    int best = 0;
    for (int v = 1; v < static_cast<int>(gt_.vertices.size()); ++v)
      if ((gt_.vertices[v] - data.points[i]).squaredNorm() < (gt_.vertices[best] - data.points[i]).squaredNorm()) best = v;
    same += best == m.vertex[i] || (gt_.vertices[best] - gt_.vertices[m.vertex[i]]).norm() < 1e-6f;
    worst = std::max(worst, static_cast<double>((gt_.vertices[m.vertex[i]] - data.points[i]).norm()));
  }
  std::printf("  %d data points, %d matched, %.1f %% to the nearest bent vertex, worst %.2f mm\n", data.size(), matched,
              100.0 * same / matched, 1e3 * worst);
  EXPECT_GT(same, 0.8 * matched);
  EXPECT_LT(worst, 0.012);  // vertex spacing ~6.5 mm plus the ED blend's deviation from the bend

  const Correspondences reversed = ReverseBackwardMatches(m, data, 0.7f);
  ASSERT_GT(reversed.size(), key_.vertices.size() / 2);
  std::vector<double> d;
  for (const Correspondence& c : reversed) {
    EXPECT_FLOAT_EQ(c.confidence, 0.7f);
    d.push_back((c.target - gt_.vertices[c.vertex]).norm());
  }
  std::sort(d.begin(), d.end());
  const double median = d[d.size() / 2], p95 = d[d.size() * 95 / 100];
  std::printf("  %zu reversed pairs: target vs bent vertex median %.2f mm, p95 %.2f mm\n", reversed.size(), 1e3 * median,
              1e3 * p95);
  EXPECT_LT(median, 0.003);
  EXPECT_LT(p95, 0.006);
}

// A thin cylinder ("arm") 1 cm beside a thick one ("torso") in the key; in the data the arm has
// moved 3.5 cm further away, and the ED graph's edges glue the two. Backward matching at the start
// warp: data points on the moved arm claim arm vertices only (none of the torso's), and the
// reversed targets carry the arm's displacement; a solve on the reversed pairs alone (λ_d = 0,
// λ_r = 400) pulls the arm towards the data.
//
// Measured (not asserted): in the full schedule the backward pass barely changes the arm's error
// here (3+0+2: 11.98 mm mean, 3+2+2: 11.52 mm, start 13.12 mm): the forward pass's data term
// already pulls the same vertices, and ARAP (λ_r 4·10³) holds the arm; see solver/README.md.
TEST_F(MatchingTest, ReversedBackwardPairsPullASeparatingPartApart) {
  int split = 0;
  key_ = TwoCylinders(0.06f, 0.025f, 0.30f, Eigen::Vector3f(0.095f, 0, 0), &split);
  gt_ = key_;
  const float shift = 0.035f;
  for (size_t v = split; v < gt_.vertices.size(); ++v) gt_.vertices[v].x() += shift;
  graph_ = testing::BruteForceGraph(key_, 0.04f);
  int cross_edges = 0;
  for (int i = 0; i < graph_.num_nodes(); ++i)
    for (int e = graph_.edge_offsets[i]; e < graph_.edge_offsets[i + 1]; ++e)
      cross_edges += (graph_.node_vertex[i] >= split) != (graph_.node_vertex[graph_.edge_targets[e]] >= split);
  ASSERT_GT(cross_edges, 0);  // the glue the data must undo
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  const int nv = static_cast<int>(key_.vertices.size());
  MatchingOptions options;
  const NonRigidProblem problem = Problem(options);
  const DataCloud data = ExtractDataCloud(problem.views, options.data_stride_px);
  const WarpField identity = WarpField::Identity(graph_.num_nodes());
  const BackwardMatches m = MatchBackward(problem, identity, data, options);
  // A data point is on the arm when it lies nearer the moved arm's axis than its radius + 5 mm.
  int arm_points = 0, arm_to_arm = 0, arm_to_torso = 0;
  for (int i = 0; i < data.size(); ++i) {
    const Eigen::Vector2f axis(0.095f + shift, 0.0f);
    const bool on_arm = (Eigen::Vector2f(data.points[i].x(), data.points[i].z()) - axis).norm() < 0.03f;
    if (!on_arm || m.vertex[i] < 0) continue;
    ++arm_points;
    (m.vertex[i] >= split ? arm_to_arm : arm_to_torso) += 1;
  }
  const Correspondences reversed = ReverseBackwardMatches(m, data, 1.0f);
  double arm_dx = 0;
  int arm_pairs = 0;
  for (const Correspondence& c : reversed)
    if (c.vertex >= split) arm_dx += c.target.x() - key_.vertices[c.vertex].x(), ++arm_pairs;
  arm_dx /= std::max(1, arm_pairs);
  std::printf("  %d cross edges; %d matched arm points: %d to arm vertices, %d to torso vertices; %d arm pairs, mean "
              "x offset %.1f mm (shift %.1f mm)\n", cross_edges, arm_points, arm_to_arm, arm_to_torso, arm_pairs,
              1e3 * arm_dx, 1e3 * shift);
  ASSERT_GT(arm_points, 200);
  EXPECT_EQ(arm_to_torso, 0);
  EXPECT_GT(arm_pairs, (nv - split) / 6);
  EXPECT_GT(arm_dx, 0.6 * shift);
  EXPECT_LT(arm_dx, 1.2 * shift);

  // The reversed pairs alone pull the glued arm towards the data once the glue is 10x weaker than
  // the default (at λ_r = 4·10³ ARAP holds the arm: measured 13.1 → 13.5 mm mean). Only ~200 arm
// vertices get pairs (the 5 cm gate and the normal gate leave the rest), and the torso's pairs pin
// the other ends of the glued edges, so the pull is weak.
  NonRigidOptions o = options.solve;
  o.data_weight = 0;
  o.reg_weight = 400;
  o.max_iterations = 5;
  WarpField warp = identity;
  SolveReport report;
  ASSERT_OK(AlignNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, reversed, o, &warp, &report));
  const Errors start = SurfaceErrors(key_, graph_, identity, gt, split, nv);
  const Errors pulled = SurfaceErrors(key_, graph_, warp, gt, split, nv);
  std::printf("  arm vs its moved GT: start mean %.2f p95 %.2f mm; reversed pairs only: mean %.2f p95 %.2f mm (%d it)\n",
              start.mean_mm, start.p95_mm, pulled.mean_mm, pulled.p95_mm, report.iterations);
  EXPECT_TRUE(report.failure.empty()) << report.failure;
  EXPECT_LT(pulled.mean_mm, 0.95 * start.mean_mm);  // measured 13.12 → 11.69 mm: a weak pull (see above)
}

// The prediction source: at the bend's warp, its targets sit on the data next to the bent vertices;
// from the identity it still returns only normal-compatible pairs within its radius. "learned" needs
// its model file (#11): a missing one is an error naming the path.
TEST_F(MatchingTest, PredictionSourceFindsNearbyCompatibleDataPoints) {
  UseBentCylinder();
  Render(gt_, 6);
  MatchingOptions options;
  const NonRigidProblem problem = Problem(options);
  const DataCloud data = ExtractDataCloud(problem.views, 2);
  const PointIndex index(data.points);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<CorrespondenceSource> source, MakeCorrespondenceSource("prediction"));
  EXPECT_EQ(source->name(), "prediction");
  const WarpField bend = BendWarp();
  Correspondences pairs;
  ASSERT_OK(source->Find({key_.vertices, key_.normals, &graph_, &bend, &data, &index}, &pairs));
  ASSERT_GT(pairs.size(), key_.vertices.size() / 2);
  std::vector<double> d;
  for (const Correspondence& c : pairs) {
    EXPECT_GT(c.confidence, 0.0f);
    EXPECT_LE(c.confidence, 1.0f);
    d.push_back((c.target - gt_.vertices[c.vertex]).norm());
  }
  std::sort(d.begin(), d.end());
  std::printf("  %zu prediction pairs at the bend warp: median %.2f mm, p95 %.2f mm from the bent vertex\n", pairs.size(),
              1e3 * d[d.size() / 2], 1e3 * d[d.size() * 95 / 100]);
  EXPECT_LT(d[d.size() / 2], 0.005);

  const WarpField identity = WarpField::Identity(graph_.num_nodes());
  ASSERT_OK(source->Find({key_.vertices, key_.normals, &graph_, &identity, &data, &index}, &pairs));
  for (const Correspondence& c : pairs) {
    EXPECT_LT((c.target - key_.vertices[c.vertex]).norm(), 0.1f + 1e-5f);
  }

  ASSERT_OK_AND_ASSIGN(std::unique_ptr<CorrespondenceSource> none, MakeCorrespondenceSource("none"));
  ASSERT_OK(none->Find({key_.vertices, key_.normals, &graph_, &bend, &data, &index}, &pairs));
  EXPECT_TRUE(pairs.empty());
  ASSERT_EQ(setenv("HOLOCAP_CORR_MODEL", "/nonexistent/corr.bin", 1), 0);
  const Result<std::unique_ptr<CorrespondenceSource>> learned = MakeCorrespondenceSource("learned");
  unsetenv("HOLOCAP_CORR_MODEL");
  ASSERT_FALSE(learned.ok());
  EXPECT_NE(learned.status().message().find("/nonexistent/corr.bin"), std::string::npos) << learned.status().message();
  EXPECT_FALSE(MakeCorrespondenceSource("magic").ok());
  // An incomplete query is an error, not a crash.
  EXPECT_FALSE(source->Find({key_.vertices, key_.normals, &graph_, nullptr, &data, &index}, &pairs).ok());
}

// The re-associating passes (forward with a source re-queried per step, backward) split one LM run
// into one-iteration calls. After an accepted step the pairs are new and the next call starts from
// initial_mu, as before; after a rejected step nothing changed (same warp, same pairs), so the next
// call continues from the damping the rejection left (SolveReport::next_mu, ×2). Restarting at
// initial_mu there repeated the rejected step unchanged on every later call: the fast armadillo
// swing with learned pairs rejected 3 of 3 forward steps (docs/benchmarks.md). The bent cylinder
// with the "none" source (no pairs; one-iteration calls all the same) rejects a step on both
// backends.
TEST_F(MatchingTest, ARejectedStepIsRetriedWithMoreDamping) {
  UseBentCylinder();
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<CorrespondenceSource> source, MakeCorrespondenceSource("none"));
  for (const NonRigidBackend backend : {NonRigidBackend::kHostCholmod, NonRigidBackend::kDevicePcg}) {
    MatchingOptions options;
    options.schedule = {6, 3, 1};
    options.solve.backend = backend;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    MatchingReport report;
    ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, source.get(), options, &warp,
                            &report));
    Print(backend == NonRigidBackend::kHostCholmod ? "host" : "device", report);
    ASSERT_TRUE(report.failure.empty()) << report.failure;
    const std::vector<SolveIteration>& f = report.forward.per_iteration;
    ASSERT_EQ(f.size(), 6u);  // one iteration per call
    const double mu0 = options.solve.initial_mu;
    EXPECT_NEAR(f[0].mu, mu0, 1e-6 * mu0);
    int retried = 0;
    for (size_t i = 1; i < f.size(); ++i) {
      std::printf("    forward %zu: mu %.3g, E %.6g, %s\n", i - 1, f[i - 1].mu, f[i - 1].energy.total,
                  f[i - 1].accepted ? "accepted" : "rejected");
      if (f[i - 1].accepted) {
        EXPECT_NEAR(f[i].mu, mu0, 1e-6 * mu0) << "step " << i;
      } else {
        EXPECT_NEAR(f[i].mu, 2 * f[i - 1].mu, 1e-6 * f[i].mu) << "step " << i << ": ×ν, ν = 2";
        EXPECT_NE(f[i].energy.total, f[i - 1].energy.total) << "step " << i << " repeats the rejected step";
        ++retried;
      }
    }
    EXPECT_GE(retried, 1) << "the scene no longer rejects a forward step: the retry is untested";
    // The backward pass likewise: a call after a rejected one starts from its next_mu.
    ASSERT_EQ(report.backward.size(), 3u);
    for (size_t b = 1; b < report.backward.size(); ++b) {
      const SolveReport& prev = report.backward[b - 1];
      const double expected = prev.per_iteration.at(0).accepted ? mu0 : prev.next_mu;
      EXPECT_NEAR(report.backward[b].per_iteration.at(0).mu, expected, 1e-6 * expected) << "backward " << b;
    }
  }
}

// A source that returns another source's pairs with their confidences multiplied by `scale`.
class ScaledSource final : public CorrespondenceSource {
 public:
  ScaledSource(const CorrespondenceSource* inner, float scale) : inner_(inner), scale_(scale) {}
  std::string_view name() const override { return "scaled"; }
  Status Find(const CorrespondenceQuery& query, Correspondences* out) const override {
    HOLOCAP_RETURN_IF_ERROR(inner_->Find(query, out));
    for (Correspondence& c : *out) c.confidence *= scale_;
    return OkStatus();
  }

 private:
  const CorrespondenceSource* inner_;
  float scale_;
};

// MatchingOptions::source_weight (reconstruct's tracking.source_weight) weighs the source's
// pairs against the data term: tracking with it at 2 is bit for bit tracking with a source whose
// confidences are twice as large, at 0 it is tracking with no pairs, and a negative or non-finite
// value is refused. From the identity with 3 forward steps, the prediction source's pairs at a
// larger weight move the bent cylinder further (they pull each vertex to its nearest data point,
// so the first steps differ).
TEST_F(MatchingTest, SourceConfidenceWeighsTheSourcePairs) {
  UseBentCylinder();
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<CorrespondenceSource> prediction, MakeCorrespondenceSource("prediction"));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<CorrespondenceSource> none, MakeCorrespondenceSource("none"));
  const ScaledSource doubled(prediction.get(), 2.0f);
  const ScaledSource zeroed(prediction.get(), 0.0f);
  auto track = [&](const CorrespondenceSource* source, float weight, MatchingReport* report) {
    MatchingOptions options;
    options.schedule = {3, 2, 2};
    options.source_weight = weight;
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    EXPECT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, source, options, &warp, report));
    EXPECT_TRUE(report->failure.empty()) << report->failure;
    return warp;
  };
  MatchingReport r_weighted, r_doubled, r_zero, r_zeroed, r_none, r_one;
  const WarpField weighted = track(prediction.get(), 2.0f, &r_weighted);
  const WarpField by_source = track(&doubled, 1.0f, &r_doubled);
  const WarpField zero = track(prediction.get(), 0.0f, &r_zero);
  const WarpField by_zeroed = track(&zeroed, 1.0f, &r_zeroed);
  const WarpField one = track(prediction.get(), 1.0f, &r_one);
  ASSERT_GT(r_weighted.source_pairs, 1000);
  EXPECT_EQ(r_weighted.source_pairs, r_doubled.source_pairs);
  int differ_from_one = 0;
  for (int k = 0; k < graph_.num_nodes(); ++k) {
    EXPECT_EQ(weighted.node_translations[k], by_source.node_translations[k]) << "node " << k;
    EXPECT_EQ(weighted.node_rotations[k], by_source.node_rotations[k]) << "node " << k;
    EXPECT_EQ(zero.node_translations[k], by_zeroed.node_translations[k]) << "node " << k;
    if (weighted.node_translations[k] != one.node_translations[k]) ++differ_from_one;
  }
  EXPECT_GT(differ_from_one, graph_.num_nodes() / 2) << "the weight changed nothing";
  // Weight 0 contributes nothing: the energy of every forward step is that of no source at all.
  const WarpField no_pairs = track(none.get(), 1.0f, &r_none);
  ASSERT_EQ(r_zero.forward.per_iteration.size(), r_none.forward.per_iteration.size());
  for (size_t i = 0; i < r_zero.forward.per_iteration.size(); ++i)
    EXPECT_DOUBLE_EQ(r_zero.forward.per_iteration[i].energy.total, r_none.forward.per_iteration[i].energy.total) << i;
  for (int k = 0; k < graph_.num_nodes(); ++k) EXPECT_EQ(zero.node_translations[k], no_pairs.node_translations[k]) << k;

  MatchingOptions bad;
  bad.source_weight = -1.0f;
  EXPECT_FALSE(bad.Validate().ok());
  bad.source_weight = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(bad.Validate().ok());
}

// The rigid pre-alignment recovers a rigid motion (5.4 cm, 10°) of the bent cylinder (no rotational
// symmetry, unlike the straight one) on its own.
TEST_F(MatchingTest, RigidPreAlignmentRecoversARigidMotion) {
  UseBentCylinder();
  const TriangleMesh shape = gt_;
  const Transform motion = MakeTransform(Eigen::Vector3d(0.05, 0.15, -0.08), Eigen::Vector3d(0.03, -0.02, 0.04));
  TriangleMesh moved = shape;
  for (size_t v = 0; v < moved.vertices.size(); ++v) {
    moved.vertices[v] = (motion * shape.vertices[v].cast<double>()).cast<float>();
    moved.normals[v] = (motion.linear() * shape.normals[v].cast<double>()).cast<float>();
  }
  Render(moved, 6);
  MatchingOptions options;
  const NonRigidProblem problem = Problem(options);
  const DataCloud data = ExtractDataCloud(problem.views, options.data_stride_px);
  const PointIndex index(data.points);
  WarpField warp = WarpField::Identity(graph_.num_nodes());
  RigidPreAlignReport report;
  // At the identity warp the skinning plays no part: the graph of the straight cylinder serves.
  ASSERT_OK(PreAlignRigid(shape.vertices, shape.normals, graph_, data, index, options, &warp, &report));
  ASSERT_TRUE(report.applied) << report.message;
  double worst = 0;
  for (size_t v = 0; v < shape.vertices.size(); ++v)
    worst = std::max(worst, ((warp.global * shape.vertices[v].cast<double>()) - motion * shape.vertices[v].cast<double>()).norm());
  std::printf("  %d iterations, %d inliers, rms %.2f mm; worst vertex %.2f mm\n", report.iterations, report.inliers,
              1e3 * report.rms_m, 1e3 * worst);
  EXPECT_LT(worst, 0.002);
}

// DataFit (MatchingReport::data_fit) against a brute-force count over every warped vertex: the
// same share at the bend's own warp and at the identity, and that share separates the two (most
// data lies on the bent surface, much less on the straight one).
TEST_F(MatchingTest, DataFitCountsTheDataOnTheWarpedSurface) {
  UseBentCylinder();
  Render(gt_, 6);
  MatchingOptions options;
  // The fit has its own distance gate: a wider backward association (as holocap align's) must not
  // change what counts as explained.
  options.backward_distance_gate_m = 0.20f;
  ASSERT_LT(options.fit_distance_gate_m, options.backward_distance_gate_m);
  const NonRigidProblem problem = Problem(options);
  const DataCloud data = ExtractDataCloud(problem.views, options.data_stride_px);
  ASSERT_GT(data.size(), 1000);
  // The cylinder's rim vertices are duplicated (side and cap normals), so the nearest vertex can be
  // a tie: [lower, upper] counts a point when all / any of its tied nearest vertices pass.
  auto brute_force = [&](const WarpField& warp) {
    std::vector<Eigen::Vector3f> p, n;
    WarpKeySurface(problem, warp, &p, &n);
    int lower = 0, upper = 0;
    for (int i = 0; i < data.size(); ++i) {
      float best_d = std::numeric_limits<float>::max();
      for (size_t v = 0; v < p.size(); ++v) best_d = std::min(best_d, (data.points[i] - p[v]).norm());
      if (best_d > options.fit_distance_gate_m) continue;
      int tied = 0, pass = 0;
      for (size_t v = 0; v < p.size(); ++v) {
        if ((data.points[i] - p[v]).norm() > best_d * (1 + 1e-5f)) continue;
        ++tied;
        if (data.normals[i].dot(n[v]) > options.backward_normal_gate &&
            std::abs(n[v].dot(data.points[i] - p[v])) <= options.fit_gate_m)
          ++pass;
      }
      lower += pass == tied;
      upper += pass > 0;
    }
    return std::pair<double, double>(static_cast<double>(lower) / data.size(), static_cast<double>(upper) / data.size());
  };
  const WarpField bend = BendWarp(), identity = WarpField::Identity(graph_.num_nodes());
  const double at_bend = DataFit(problem, bend, data, options);
  const double at_identity = DataFit(problem, identity, data, options);
  std::printf("  data fit: bend %.4f, identity %.4f\n", at_bend, at_identity);
  for (const auto& [fit, bounds] : {std::pair(at_bend, brute_force(bend)), std::pair(at_identity, brute_force(identity))}) {
    EXPECT_GE(fit, bounds.first);
    EXPECT_LE(fit, bounds.second);
    EXPECT_LT(bounds.second - bounds.first, 0.03);  // ties: points nearest the rim (1.9 % at the identity)
  }
  EXPECT_GT(at_bend, 0.98);  // measured 0.992
  EXPECT_LT(at_identity, 0.9);  // measured 0.844

  // The bent key slid 8 cm along its axis: the data past its end is 5–8 cm from the rim vertices,
  // beside their tangent planes. The backward association reaches it at the wider gate; the fit
  // is the same at either gate (0.622 would be counted at 20 cm instead of 0.609).
  WarpField slid = bend;
  for (Eigen::Vector3f& t : slid.node_translations) t.y() += 0.08f;
  MatchingOptions narrow = options;
  narrow.backward_distance_gate_m = narrow.fit_distance_gate_m;
  const int wide_matched = MatchBackward(problem, slid, data, options).matched;
  const int narrow_matched = MatchBackward(problem, slid, data, narrow).matched;
  std::printf("  slid 8 cm: backward matches %d (20 cm) / %d (5 cm) of %d, fit %.4f\n", wide_matched, narrow_matched,
              data.size(), DataFit(problem, slid, data, options));
  EXPECT_GT(wide_matched, narrow_matched + data.size() / 40);  // measured +192 of 3 084
  EXPECT_EQ(DataFit(problem, slid, data, options), DataFit(problem, slid, data, narrow));
}

// Step 6: a retry that fits better replaces the default run's warp, and it is then exactly what
// tracking with the recovery schedule gives; a retry that fits worse leaves the default run's warp
// untouched. Below recovery_min_fit only: at 0 no retry runs.
TEST_F(MatchingTest, RecoveryKeepsTheRetryOnlyWhenItFitsBetter) {
  UseBentCylinder();
  gt_ = testing::Bend{.kappa = 3 * 1.745}.Apply(key_);  // 90° over 30 cm: one forward step is not enough
  Render(gt_, 6);
  ASSERT_OK_AND_ASSIGN(MeshDistance gt, MeshDistance::Build(gt_));
  auto track = [&](const MatchingOptions& options, MatchingReport* report) {
    WarpField warp = WarpField::Identity(graph_.num_nodes());
    EXPECT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, nullptr, options, &warp, report));
    EXPECT_TRUE(report->failure.empty()) << report->failure;
    return warp;
  };
  MatchingOptions short_run;
  short_run.schedule = {1, 0, 1};
  MatchingOptions long_run;
  long_run.schedule = {12, 2, 4};
  MatchingReport r_short, r_long, r_recovered, r_kept;
  const WarpField w_short = track(short_run, &r_short);
  const WarpField w_long = track(long_run, &r_long);
  EXPECT_FALSE(r_short.recovery_tried);
  EXPECT_DOUBLE_EQ(r_short.fit(), r_short.data_fit);
  {
    const Errors a = SurfaceErrors(key_, graph_, w_short, gt), b = SurfaceErrors(key_, graph_, w_long, gt);
    std::printf("  short fit %.4f mean %.2f p95 %.2f; long fit %.4f mean %.2f p95 %.2f\n", r_short.data_fit, a.mean_mm,
                a.p95_mm, r_long.data_fit, b.mean_mm, b.p95_mm);
  }
  ASSERT_GT(r_long.data_fit, r_short.data_fit + 0.01) << "the scene does not separate the two schedules";

  MatchingOptions recover = short_run;
  recover.recovery_min_fit = 1.0f;  // always retry
  recover.recovery_schedule = long_run.schedule;
  const WarpField w_recovered = track(recover, &r_recovered);
  EXPECT_TRUE(r_recovered.recovery_tried);
  EXPECT_TRUE(r_recovered.recovered);
  EXPECT_DOUBLE_EQ(r_recovered.data_fit, r_short.data_fit);
  EXPECT_NEAR(r_recovered.recovery_fit, r_long.data_fit, 1e-6);
  EXPECT_DOUBLE_EQ(r_recovered.fit(), r_recovered.recovery_fit);
  EXPECT_EQ(r_recovered.final.iterations, r_long.final.iterations);
  EXPECT_EQ(r_recovered.iterations, r_short.iterations + r_long.iterations);
  for (int k = 0; k < graph_.num_nodes(); ++k)
    EXPECT_LT((w_recovered.node_translations[k] - w_long.node_translations[k]).norm(), 1e-5f) << "node " << k;
  const Errors e_short = SurfaceErrors(key_, graph_, w_short, gt), e_recovered = SurfaceErrors(key_, graph_, w_recovered, gt);
  std::printf("  fit %.4f → %.4f; mean %.2f → %.2f mm, p95 %.2f → %.2f mm\n", r_short.data_fit, r_recovered.fit(),
              e_short.mean_mm, e_recovered.mean_mm, e_short.p95_mm, e_recovered.p95_mm);
  EXPECT_LT(e_recovered.mean_mm, e_short.mean_mm);

  // The other way round: the long run retried with the short schedule keeps its own warp.
  MatchingOptions keep = long_run;
  keep.recovery_min_fit = 1.0f;
  keep.recovery_schedule = short_run.schedule;
  const WarpField w_kept = track(keep, &r_kept);
  EXPECT_TRUE(r_kept.recovery_tried);
  EXPECT_FALSE(r_kept.recovered);
  EXPECT_DOUBLE_EQ(r_kept.fit(), r_long.data_fit);
  for (int k = 0; k < graph_.num_nodes(); ++k) EXPECT_EQ(w_kept.node_translations[k], w_long.node_translations[k]) << k;

  // recovery_continue: the retry starts from the default run's warp, so (without a rigid step, which
  // would move the start) it is exactly tracking with the recovery schedule from that warp.
  MatchingOptions cont = short_run;
  cont.rigid_iterations = 0;
  cont.recovery_min_fit = 1.0f;
  cont.recovery_schedule = long_run.schedule;
  cont.recovery_continue = true;
  MatchingOptions plain = short_run;
  plain.rigid_iterations = 0;
  MatchingReport r_cont, r_plain, r_from;
  const WarpField w_plain = track(plain, &r_plain);
  const WarpField w_cont = track(cont, &r_cont);
  MatchingOptions from = long_run;
  from.rigid_iterations = 0;
  WarpField w_from = w_plain;
  ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, nullptr, from, &w_from, &r_from));
  EXPECT_TRUE(r_cont.recovery_tried);
  EXPECT_NEAR(r_cont.recovery_fit, r_from.data_fit, 1e-6);
  EXPECT_TRUE(r_cont.recovered);
  for (int k = 0; k < graph_.num_nodes(); ++k)
    EXPECT_LT((w_cont.node_translations[k] - w_from.node_translations[k]).norm(), 1e-5f) << "node " << k;

  // recovery_source: the retry's pairs come from it, queried at the retry's start. With no source
  // for the default passes and the prediction source for the retry, the retry is exactly tracking
  // with the prediction source under the recovery schedule, source weight, ARAP weight
  // (recovery_reg_weight) and correspondence kernel (recovery_corr_tau_m); its fit is that run's, and
  // the warp is that run's if it fitted better, the default passes' (the short run's) if not.
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<CorrespondenceSource> prediction, MakeCorrespondenceSource("prediction"));
  MatchingOptions with_source = short_run;
  with_source.refresh_source = false;
  with_source.recovery_min_fit = 1.0f;
  with_source.recovery_schedule = {3, 0, 1};
  with_source.recovery_source_weight = 2.0f;
  with_source.recovery_reg_weight = 0.5f * short_run.solve.reg_weight;  // the retry's own ARAP weight
  with_source.recovery_corr_tau_m = 0.25f * short_run.solve.corr_tau_m;  // and its own τ_c
  MatchingOptions direct = with_source;
  direct.recovery_min_fit = 0;
  direct.schedule = with_source.recovery_schedule;
  direct.source_weight = with_source.recovery_source_weight;
  direct.solve.reg_weight = with_source.recovery_reg_weight;
  direct.solve.corr_tau_m = with_source.recovery_corr_tau_m;
  MatchingReport r_src, r_direct;
  WarpField w_src = WarpField::Identity(graph_.num_nodes()), w_direct = w_src;
  ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, nullptr, with_source, &w_src, &r_src,
                          nullptr, prediction.get()));
  ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, prediction.get(), direct, &w_direct,
                          &r_direct));
  EXPECT_EQ(r_src.source_pairs, 0);  // the default passes had none
  EXPECT_TRUE(r_src.recovery_tried);
  EXPECT_NEAR(r_src.recovery_fit, r_direct.data_fit, 1e-6);
  std::printf("  retry with the prediction source: fit %.4f → %.4f (%s)\n", r_src.data_fit, r_src.recovery_fit,
              r_src.recovered ? "kept" : "not kept");
  EXPECT_EQ(r_src.recovered, r_direct.data_fit > r_src.data_fit + with_source.recovery_margin);
  EXPECT_DOUBLE_EQ(r_src.data_fit, r_short.data_fit);
  const WarpField& expected = r_src.recovered ? w_direct : w_short;
  for (int k = 0; k < graph_.num_nodes(); ++k)
    EXPECT_LT((w_src.node_translations[k] - expected.node_translations[k]).norm(), 1e-5f) << "node " << k;

  MatchingOptions bad;
  bad.recovery_min_fit = 1.5f;
  EXPECT_FALSE(bad.Validate().ok());
  bad.recovery_min_fit = std::numeric_limits<float>::quiet_NaN();
  EXPECT_FALSE(bad.Validate().ok());
  bad.recovery_min_fit = 0.9f;
  bad.recovery_schedule = {0, 2, 0};
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.fit_gate_m = 0;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.fit_distance_gate_m = -0.05f;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.recovery_reg_weight = -1;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.schedule.pairs = -1;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.recovery_min_fit = 0.9f;
  bad.recovery_schedule.pairs = 1001;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.recovery_corr_tau_m = std::numeric_limits<float>::infinity();
  EXPECT_FALSE(bad.Validate().ok());
}

TEST_F(MatchingTest, InvalidOptionsAndEmptyDataAreReported) {
  UseBentCylinder();
  Render(gt_, 2);
  WarpField warp = WarpField::Identity(graph_.num_nodes());
  MatchingReport report;
  MatchingOptions bad;
  bad.schedule = {0, 2, 0};
  EXPECT_FALSE(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, nullptr, bad, &warp, &report).ok());
  bad = {};
  bad.schedule.forward = -1;
  EXPECT_FALSE(bad.Validate().ok());
  bad = {};
  bad.backward_distance_gate_m = 0;
  EXPECT_FALSE(bad.Validate().ok());
  // No foreground: every depth pixel zero.
  for (capture::Frame& f : set_.frames) f.depth.counts = Image<uint16_t>(f.depth.counts.width(), f.depth.counts.height());
  ASSERT_OK(fusion::BuildViews(*registry_, set_, rig_, {}, &views_));
  ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, nullptr, {}, &warp, &report));
  EXPECT_FALSE(report.failure.empty());
  EXPECT_FALSE(report.converged);
  for (int k = 0; k < warp.num_nodes(); ++k) EXPECT_EQ(warp.node_translations[k], Eigen::Vector3f::Zero());
}

}  // namespace
}  // namespace holocap::solver
