#include "core/surface_metrics.h"

#include <gtest/gtest.h>

#include "core/ply_io.h"
#include "support/test_env.h"
#include "tests/core/test_meshes.h"

namespace holocap {
namespace {

TEST(SurfaceMetricsTest, IcosphereIsClosedAndOutwardFacing) {
  const TriangleMesh sphere = testing::MakeIcosphere(0.5, 4);
  EXPECT_EQ(sphere.num_triangles(), 20u * 256u);
  double volume = 0;  // divergence theorem: positive for outward (counter-clockwise) winding
  for (const Eigen::Vector3i& t : sphere.triangles)
    volume += sphere.vertices[t[0]].cast<double>().dot(
                  sphere.vertices[t[1]].cast<double>().cross(sphere.vertices[t[2]].cast<double>())) / 6;
  EXPECT_NEAR(volume, 4.0 / 3.0 * M_PI * 0.125, 0.01 * volume);
}

TEST(SurfaceMetricsTest, GroundTruthAgainstItselfIsPerfect) {
  const TriangleMesh sphere = testing::MakeIcosphere(0.5, 4, Eigen::Vector3d(0, 1, 0));
  ASSERT_OK_AND_ASSIGN(SurfaceDistances d, ComputeSurfaceDistances(sphere, sphere, {.num_samples = 20000}));
  const SurfaceMetrics m = SummarizeSurfaceDistances(d);
  EXPECT_EQ(m.accuracy_samples, 20000);
  EXPECT_LT(m.accuracy_max_mm, 1e-6);
  EXPECT_LT(m.accuracy_mean_mm, 1e-6);
  EXPECT_EQ(m.completeness_5mm, 1.0);
  EXPECT_EQ(m.completeness_10mm, 1.0);
}

TEST(SurfaceMetricsTest, TwoMillimetreNormalOffsetGivesTwoMillimetres) {
  const TriangleMesh sphere = testing::MakeIcosphere(0.5, 4, Eigen::Vector3d(0, 1, 0));
  for (double offset_m : {0.002, -0.002}) {
    const TriangleMesh shifted = testing::OffsetAlongNormals(sphere, offset_m);
    ASSERT_OK_AND_ASSIGN(SurfaceDistances d, ComputeSurfaceDistances(shifted, sphere, {.num_samples = 20000}));
    const SurfaceMetrics m = SummarizeSurfaceDistances(d);
    EXPECT_NEAR(m.accuracy_mean_mm, 2.0, 0.1) << offset_m;
    EXPECT_NEAR(m.accuracy_median_mm, 2.0, 0.1) << offset_m;
    EXPECT_NEAR(m.accuracy_rms_mm, 2.0, 0.1) << offset_m;
    EXPECT_NEAR(m.accuracy_p95_mm, 2.0, 0.1) << offset_m;
    EXPECT_EQ(m.completeness_5mm, 1.0);
    EXPECT_EQ(m.completeness_10mm, 1.0);
  }
}

TEST(SurfaceMetricsTest, OffsetBunnyGivesOffsetAccuracyOnSmoothParts) {
  // A real scan: open boundaries and thin ears, so only the median is held to the offset.
  ASSERT_OK_AND_ASSIGN(TriangleMesh bunny,
                       ReadPly((testing::SharedDataDir() / "3d-assets/scans/bun_zipper.ply").string()));
  const TriangleMesh shifted = testing::OffsetAlongNormals(bunny, 0.002);
  ASSERT_OK_AND_ASSIGN(SurfaceDistances d, ComputeSurfaceDistances(shifted, bunny, {.num_samples = 10000}));
  const SurfaceMetrics m = SummarizeSurfaceDistances(d);
  EXPECT_NEAR(m.accuracy_median_mm, 2.0, 0.1);
  EXPECT_LE(m.accuracy_mean_mm, 2.0 + 1e-3);  // the closest point is never farther than the offset
  EXPECT_GT(m.completeness_5mm, 0.99);
}

TEST(SurfaceMetricsTest, CompletenessCountsMissingParts) {
  // Output = the upper half of the sphere's triangles: about half the GT is more than 10 mm away.
  const TriangleMesh sphere = testing::MakeIcosphere(0.5, 3);
  TriangleMesh half = sphere;
  half.triangles.clear();
  for (const Eigen::Vector3i& t : sphere.triangles)
    if (sphere.vertices[t[0]].y() + sphere.vertices[t[1]].y() + sphere.vertices[t[2]].y() > 0)
      half.triangles.push_back(t);
  ASSERT_OK_AND_ASSIGN(SurfaceDistances d, ComputeSurfaceDistances(half, sphere, {.num_samples = 20000}));
  const SurfaceMetrics m = SummarizeSurfaceDistances(d);
  EXPECT_LT(m.accuracy_max_mm, 1e-6);
  // Area share of the kept half plus the 10 mm band below its rim (a 1 cm band of a 0.5 m sphere
  // holds about 1% of the area), with sampling noise.
  EXPECT_NEAR(m.completeness_10mm, 0.51, 0.02);
  EXPECT_LT(m.completeness_5mm, m.completeness_10mm);
}

TEST(SurfaceMetricsTest, TriangleCurvatureIsTheInverseRadiusOfASphere) {
  // Neighbouring face normals of a sphere turn by the arc between the centroids, and centroids lie
  // inside the sphere, so the curvature is a little above 1/r (1.10/r measured) and scales as 1/r.
  for (double r : {0.05, 0.2}) {
    const std::vector<double> k = TriangleCurvature(testing::MakeIcosphere(r, 4));
    ASSERT_EQ(k.size(), 20u * 256u);
    EXPECT_GT(Quantile(k, 0.5), 1.0 / r) << r;
    EXPECT_LT(Quantile(k, 0.5), 1.2 / r) << r;
    EXPECT_GT(Quantile(k, 0.0), 0.8 / r) << r;
  }
  // Two coplanar triangles: 0; folded by 90°: the angle over the centroid distance.
  TriangleMesh quad;
  quad.vertices = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
  quad.triangles = {{0, 1, 2}, {0, 2, 3}};
  EXPECT_EQ(TriangleCurvature(quad), (std::vector<double>{0.0, 0.0}));
  quad.vertices[3] = {0, 0, 1};  // triangle 1 folds up about the diagonal
  const std::vector<double> folded = TriangleCurvature(quad);
  EXPECT_GT(folded[0], 0.5);
  EXPECT_EQ(folded[0], folded[1]);
  // The split keeps only samples on marked triangles, and p99.9 lies between p95 and max.
  SurfaceDistances d;
  for (int i = 0; i < 2000; ++i) {
    d.accuracy_m.push_back(1e-6 * i);
    d.accuracy_gt_triangle.push_back(i % 2);
  }
  const SurfaceDistances odd = SelectAccuracy(d, {false, true});
  EXPECT_EQ(odd.accuracy_m.size(), 1000u);
  const SurfaceMetrics m = SummarizeSurfaceDistances(d);
  EXPECT_NEAR(m.accuracy_p999_mm, 1e-3 * 1997.001, 1e-9);  // position 0.999 · 1999
}

TEST(SurfaceMetricsTest, QuantileInterpolatesLikeNumpy) {
  EXPECT_DOUBLE_EQ(Quantile({4, 1, 3, 2}, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(Quantile({1, 2, 3, 4, 5}, 0.95), 4.8);
  EXPECT_DOUBLE_EQ(Quantile({}, 0.5), 0);
}

TEST(SurfaceMetricsTest, EmptyMeshErrorNamesWhichMesh) {
  const TriangleMesh sphere = testing::MakeIcosphere(0.5, 1);
  Result<SurfaceDistances> r = ComputeSurfaceDistances(TriangleMesh{}, sphere);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("output mesh"), std::string::npos);
  r = ComputeSurfaceDistances(sphere, TriangleMesh{});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("ground-truth mesh"), std::string::npos);
}

}  // namespace
}  // namespace holocap
