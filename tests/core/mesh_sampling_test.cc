#include "core/mesh_sampling.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <numeric>

#include "core/mesh_distance.h"
#include "core/ply_io.h"
#include "support/test_env.h"

namespace holocap {
namespace {

TEST(MeshSamplingTest, SampleShareMatchesAreaShareOnBunny) {
  ASSERT_OK_AND_ASSIGN(TriangleMesh scan,
                       ReadPly((testing::SharedDataDir() / "3d-assets/scans/bun_zipper.ply").string()));
  // Split every triangle of the lower part into 3 around its centroid: same surface, 3x the
  // triangles, so per-triangle (rather than per-area) sampling would badly over-weight it.
  TriangleMesh bunny;
  bunny.vertices = scan.vertices;
  std::vector<bool> lower;
  for (const Eigen::Vector3i& t : scan.triangles) {
    const Eigen::Vector3f centroid = (scan.vertices[t[0]] + scan.vertices[t[1]] + scan.vertices[t[2]]) / 3;
    if (centroid.y() >= 0.11f) {
      bunny.triangles.push_back(t);
      lower.push_back(false);
      continue;
    }
    const int c = static_cast<int>(bunny.vertices.size());
    bunny.vertices.push_back(centroid);
    for (int k = 0; k < 3; ++k) {
      bunny.triangles.emplace_back(t[k], t[(k + 1) % 3], c);
      lower.push_back(true);
    }
  }
  const int n = 200000;
  ASSERT_OK_AND_ASSIGN(MeshSamples s, SampleMeshSurface(bunny, {.num_samples = n, .seed = 9}));
  ASSERT_EQ(s.points.size(), static_cast<size_t>(n));
  const std::vector<double> areas = TriangleAreas(bunny);
  const double total = std::accumulate(areas.begin(), areas.end(), 0.0);
  double lower_area = 0;
  int lower_count = 0;
  for (size_t f = 0; f < bunny.num_triangles(); ++f) {
    lower_area += lower[f] ? areas[f] : 0;
    lower_count += lower[f];
  }
  int in_lower = 0;
  for (int f : s.triangles) in_lower += lower[f];
  EXPECT_NEAR(static_cast<double>(in_lower) / n, lower_area / total, 0.01);
  // The area share differs from the triangle-count share, so the check has teeth.
  EXPECT_GT(static_cast<double>(lower_count) / bunny.num_triangles() - lower_area / total, 0.1);
}

TEST(MeshSamplingTest, PointsAreUniformInsideATriangleAndOnIt) {
  // One triangle plus a tiny one: the four midpoint sub-triangles of the big one get 1/4 each.
  TriangleMesh mesh;
  mesh.vertices = {{0, 0, 0}, {2, 0, 0}, {0, 1, 0}, {5, 5, 5}, {5.001f, 5, 5}, {5, 5.001f, 5}};
  mesh.triangles = {{0, 1, 2}, {3, 4, 5}};
  const int n = 100000;
  ASSERT_OK_AND_ASSIGN(MeshSamples s, SampleMeshSurface(mesh, {.num_samples = n, .seed = 4}));
  ASSERT_OK_AND_ASSIGN(MeshDistance surface, MeshDistance::Build(mesh));
  int counts[4] = {0, 0, 0, 0};
  for (int i = 0; i < n; ++i) {
    ASSERT_LT(surface.Distance(s.points[i]), 1e-12);
    if (s.triangles[i] != 0) continue;
    const double x = s.points[i].x() / 2, y = s.points[i].y();  // map to the unit right triangle
    counts[x > 0.5 ? 1 : y > 0.5 ? 2 : x + y < 0.5 ? 0 : 3]++;
  }
  for (int k = 0; k < 4; ++k) EXPECT_NEAR(counts[k] / static_cast<double>(n), 0.25, 0.01) << "sub-triangle " << k;
}

TEST(MeshSamplingTest, SameSeedSamePointsAndDegenerateTrianglesNeverPicked) {
  TriangleMesh mesh;
  mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {2, 0, 0}};
  mesh.triangles = {{0, 1, 3}, {0, 1, 2}, {1, 1, 2}};  // first and last have zero area
  ASSERT_OK_AND_ASSIGN(MeshSamples a, SampleMeshSurface(mesh, {.num_samples = 1000, .seed = 7}));
  ASSERT_OK_AND_ASSIGN(MeshSamples b, SampleMeshSurface(mesh, {.num_samples = 1000, .seed = 7}));
  EXPECT_EQ(a.points, b.points);
  for (int f : a.triangles) EXPECT_EQ(f, 1);
}

TEST(MeshSamplingTest, BadInputIsInvalidArgument) {
  TriangleMesh mesh;
  EXPECT_EQ(SampleMeshSurface(mesh, {}).status().code(), StatusCode::kInvalidArgument);
  mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}};
  mesh.triangles = {{0, 1, 2}};
  EXPECT_EQ(SampleMeshSurface(mesh, {}).status().code(), StatusCode::kInvalidArgument);  // zero area
  mesh.triangles = {{0, 1, 3}};
  EXPECT_EQ(SampleMeshSurface(mesh, {}).status().code(), StatusCode::kInvalidArgument);
  mesh.vertices.emplace_back(0, 1, 0);
  EXPECT_EQ(SampleMeshSurface(mesh, {.num_samples = 0}).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap
