#include "core/part_metrics.h"

#include <gtest/gtest.h>

#include "core/mesh_sampling.h"
#include "support/test_env.h"
#include "tests/core/test_meshes.h"

namespace holocap {
namespace {

using testing::MakeIcosphere;
using testing::MeshUnion;
using testing::OffsetAlongNormals;

// The vertex of `m` in [first, last) closest to p.
int ClosestVertex(const TriangleMesh& m, int first, int last, const Eigen::Vector3f& p) {
  int best = first;
  for (int v = first; v < last; ++v)
    if ((m.vertices[v] - p).norm() < (m.vertices[best] - p).norm()) best = v;
  return best;
}

// Two spheres 50 mm apart: two parts, separated. Reconstructed apart they are not bridged; one
// sliver triangle joining the two reconstructions into one component is a bridge.
TEST(PartMetricsTest, SeparatedSpheresAreBridgedOnlyWhenOneComponentSpansThem) {
  const double r = 0.1;
  const TriangleMesh a = MakeIcosphere(r, 4), b = MakeIcosphere(r, 4, Eigen::Vector3d(0.25, 0, 0));
  const TriangleMesh gt = MeshUnion(a, b);
  ASSERT_OK_AND_ASSIGN(MeshSamples s, SampleMeshSurface(gt, {.num_samples = 20000, .seed = 2}));
  TriangleMesh apart = MeshUnion(OffsetAlongNormals(a, 0.001), OffsetAlongNormals(b, 0.001));
  ASSERT_OK_AND_ASSIGN(PartSeparation sep,
                       MeasurePartSeparation(apart, gt, s.points, s.triangles, {.contact_radius_m = 0.08}));
  EXPECT_EQ(sep.parts, 2);
  EXPECT_NEAR(sep.gap_m, 0.05, 0.003);  // sampled: the closest sample is within a few mm of the pole
  EXPECT_TRUE(sep.separated);
  EXPECT_FALSE(sep.bridged);
  // The contact region (here within 80 mm of the other part) is the facing caps only.
  int contact = 0;
  for (size_t i = 0; i < s.points.size(); ++i) ASSERT_GE(sep.sample_part[i], 0);
  ASSERT_EQ(sep.contact_triangles.size(), gt.triangles.size());
  for (size_t t = 0; t < gt.triangles.size(); ++t) {
    if (!sep.contact_triangles[t]) continue;
    ++contact;
    const float x = gt.vertices[gt.triangles[t][0]].x();
    EXPECT_TRUE(t < a.triangles.size() ? x > 0.0f : x < 0.25f) << t;
  }
  EXPECT_GT(contact, 0);

  const int na = static_cast<int>(a.vertices.size());
  TriangleMesh joined = apart;
  const int pa = ClosestVertex(joined, 0, na, Eigen::Vector3f(0.1f, 0, 0));
  const int pb = ClosestVertex(joined, na, static_cast<int>(joined.vertices.size()), Eigen::Vector3f(0.15f, 0, 0));
  joined.triangles.push_back(Eigen::Vector3i(pa, pb, joined.triangles[0][0]));
  ASSERT_OK_AND_ASSIGN(PartSeparation bridged, MeasurePartSeparation(joined, gt, s.points, s.triangles));
  EXPECT_TRUE(bridged.bridged);
  EXPECT_GT(bridged.bridge_vertices, 1000);  // every vertex of the smaller side is near its part
}

// Overlapping parts are in contact, not separated; one part is no separation at all.
TEST(PartMetricsTest, TouchingPartsAreNotSeparatedAndOnePartIsNone) {
  const TriangleMesh gt = MeshUnion(MakeIcosphere(0.1, 3), MakeIcosphere(0.1, 3, Eigen::Vector3d(0.195, 0, 0)));
  ASSERT_OK_AND_ASSIGN(MeshSamples s, SampleMeshSurface(gt, {.num_samples = 5000, .seed = 3}));
  ASSERT_OK_AND_ASSIGN(PartSeparation touching, MeasurePartSeparation(gt, gt, s.points, s.triangles));
  EXPECT_EQ(touching.parts, 2);
  EXPECT_LT(touching.gap_m, 0.003);
  EXPECT_FALSE(touching.separated);
  EXPECT_FALSE(touching.bridged);

  const TriangleMesh one = MakeIcosphere(0.1, 3);
  ASSERT_OK_AND_ASSIGN(MeshSamples t, SampleMeshSurface(one, {.num_samples = 1000, .seed = 4}));
  ASSERT_OK_AND_ASSIGN(PartSeparation single, MeasurePartSeparation(one, one, t.points, t.triangles));
  EXPECT_EQ(single.parts, 1);
  EXPECT_FALSE(single.separated);
  EXPECT_FALSE(MeasurePartSeparation(TriangleMesh{}, one, t.points, t.triangles).ok());
}

}  // namespace
}  // namespace holocap
