#include "core/mesh_distance.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "core/ply_io.h"
#include "support/test_env.h"

namespace holocap {
namespace {

// Independent reference: project onto the plane; if the projection is inside (barycentric
// coordinates all >= 0) that is the answer, else the best of the three edge segments.
Eigen::Vector3d ReferenceClosestPoint(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                      const Eigen::Vector3d& c) {
  auto on_segment = [&](const Eigen::Vector3d& s, const Eigen::Vector3d& e) {
    const Eigen::Vector3d d = e - s;
    const double t = std::clamp((p - s).dot(d) / d.squaredNorm(), 0.0, 1.0);
    return Eigen::Vector3d(s + t * d);
  };
  const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
  const Eigen::Vector3d q = p - n * n.dot(p - a);
  // Barycentrics by signed sub-triangle areas.
  const double area = (b - a).cross(c - a).dot(n);
  const double u = (c - b).cross(q - b).dot(n) / area;
  const double v = (a - c).cross(q - c).dot(n) / area;
  const double w = 1 - u - v;
  if (u >= 0 && v >= 0 && w >= 0) return q;
  Eigen::Vector3d best = on_segment(a, b);
  for (const Eigen::Vector3d& s : {on_segment(b, c), on_segment(c, a)})
    if ((s - p).norm() < (best - p).norm()) best = s;
  return best;
}

TEST(MeshDistanceTest, ClosestPointOnTriangleMatchesBruteForceReference) {
  std::mt19937 prng(42);
  std::uniform_real_distribution<double> u(-1, 1);
  auto random_point = [&] { return Eigen::Vector3d(u(prng), u(prng), u(prng)); };
  int face_hits = 0;
  for (int trial = 0; trial < 20000; ++trial) {
    const Eigen::Vector3d a = random_point(), b = random_point(), c = random_point();
    if ((b - a).cross(c - a).norm() < 1e-3) continue;  // the reference needs a well-defined plane
    // Half the queries sit above the face, half anywhere, so every Voronoi region is exercised.
    const Eigen::Vector3d n_hat = (b - a).cross(c - a).normalized();
    const double r1 = std::abs(u(prng)), r2 = std::abs(u(prng));
    const Eigen::Vector3d inside = a + std::min(r1, r2) * (b - a) + (std::max(r1, r2) - std::min(r1, r2)) * (c - a);
    const Eigen::Vector3d p = trial % 2 ? Eigen::Vector3d(2.0 * random_point()) : Eigen::Vector3d(inside + u(prng) * n_hat);
    const Eigen::Vector3d got = ClosestPointOnTriangle(p, a, b, c);
    const Eigen::Vector3d want = ReferenceClosestPoint(p, a, b, c);
    ASSERT_NEAR((got - p).norm(), (want - p).norm(), 1e-6) << "trial " << trial;
    ASSERT_LT((got - want).norm(), 1e-6) << "trial " << trial;
    const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
    face_hits += std::abs((p - got).normalized().dot(n)) > 1 - 1e-9;
  }
  // All Voronoi regions were exercised: a good share of answers lie inside the face.
  EXPECT_GT(face_hits, 8000);
  EXPECT_LT(face_hits, 16000);
}

TEST(MeshDistanceTest, DegenerateTriangleGivesSegmentDistance) {
  const Eigen::Vector3d a(0, 0, 0), b(1, 0, 0), c(2, 0, 0);
  const Eigen::Vector3d q = ClosestPointOnTriangle(Eigen::Vector3d(1.5, 1, 0), a, b, c);
  EXPECT_LT((q - Eigen::Vector3d(1.5, 0, 0)).norm(), 1e-12);
  EXPECT_LT((ClosestPointOnTriangle(Eigen::Vector3d(3, 0, 1), a, a, a) - a).norm(), 1e-12);
}

TEST(MeshDistanceTest, TreeQueryMatchesLinearScanOnBunny) {
  ASSERT_OK_AND_ASSIGN(TriangleMesh bunny,
                       ReadPly((testing::SharedDataDir() / "3d-assets/scans/bun_zipper.ply").string()));
  ASSERT_OK_AND_ASSIGN(MeshDistance tree, MeshDistance::Build(bunny));
  EXPECT_EQ(tree.num_triangles(), bunny.num_triangles());
  std::mt19937 prng(3);
  std::uniform_real_distribution<double> u(-0.15, 0.15);
  for (int i = 0; i < 30; ++i) {
    const Eigen::Vector3d p(u(prng), 0.1 + u(prng), u(prng));
    double best = std::numeric_limits<double>::infinity();
    for (const Eigen::Vector3i& t : bunny.triangles)
      best = std::min(best, (ClosestPointOnTriangle(p, bunny.vertices[t[0]].cast<double>(),
                                                    bunny.vertices[t[1]].cast<double>(),
                                                    bunny.vertices[t[2]].cast<double>()) - p).norm());
    const MeshDistance::Closest c = tree.Query(p);
    ASSERT_NEAR(c.distance, best, 1e-12) << "point " << i;
    EXPECT_NEAR((c.point - p).norm(), c.distance, 1e-12);
    ASSERT_GE(c.triangle, 0);
  }
}

TEST(MeshDistanceTest, EmptyMeshIsInvalidArgument) {
  Result<MeshDistance> r = MeshDistance::Build(TriangleMesh{});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap
