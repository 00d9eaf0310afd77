#include "core/winding_number.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/mesh_sampling.h"
#include "tests/core/test_meshes.h"

namespace holocap {
namespace {

using testing::MakeIcosphere;
using testing::MeshUnion;

// Inside a closed sphere the winding number is 1, outside 0; the tree's far-field sum agrees with
// the exact per-triangle sum.
TEST(WindingNumberTest, SphereIsOneInsideAndZeroOutsideAndTheTreeMatchesTheExactSum) {
  const double radius = 0.1;
  const TriangleMesh sphere = MakeIcosphere(radius, 4);  // 5 120 triangles
  const WindingNumber winding(sphere);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-0.15, 0.15);
  int inside = 0, outside = 0;
  double worst = 0;
  for (int i = 0; i < 2000; ++i) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    const double r = p.norm();
    if (std::abs(r - radius) < 0.003) continue;  // the faceted surface lies within 0.3 mm of the sphere
    const double exact = winding.Exact(p), fast = winding.At(p);
    worst = std::max(worst, std::abs(fast - exact));
    if (r < radius) {
      ++inside;
      EXPECT_NEAR(exact, 1.0, 1e-9) << p.transpose();
    } else {
      ++outside;
      EXPECT_NEAR(exact, 0.0, 1e-9) << p.transpose();
    }
  }
  EXPECT_GT(inside, 50);
  EXPECT_GT(outside, 1000);
  std::printf("far-field vs exact: max |Δw| %.2e over %d points\n", worst, inside + outside);
  EXPECT_LT(worst, 2e-2);  // measured 1.46e-2 (beta 3)
}

// Two overlapping spheres as one soup (a skinned arm through a torso): the surface of each inside
// the other is buried, exactly the spherical cap |p − c_other| < R. With a gap between them
// nothing is.
TEST(WindingNumberTest, SurfaceBuriedFindsTheCapInsideTheOtherSphere) {
  const double radius = 0.1, offset = 0.001;
  const Eigen::Vector3d ca(0, 0, 0), cb(0.15, 0, 0);
  const TriangleMesh a = MakeIcosphere(radius, 5, ca);
  const TriangleMesh both = MeshUnion(a, MakeIcosphere(radius, 5, cb));
  Result<MeshSamples> s = SampleMeshSurface(both, {.num_samples = 20000, .seed = 3});
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  const std::vector<bool> buried = SurfaceBuried(both, s->points, s->triangles, offset);
  ASSERT_EQ(buried.size(), s->points.size());
  int n = 0, disagree = 0, count = 0;
  for (size_t i = 0; i < buried.size(); ++i) {
    const Eigen::Vector3d& p = s->points[i];
    const bool on_a = static_cast<size_t>(s->triangles[i]) < a.triangles.size();
    const Eigen::Vector3d other = on_a ? cb : ca;
    const double depth = radius - (p - other).norm();  // > 0: inside the other sphere
    count += buried[i];
    if (std::abs(depth) < 0.002) continue;  // within 2 mm of the intersection circle: either answer
    ++n;
    disagree += buried[i] != (depth > 0);
  }
  // Each sphere's cap inside the other: (1 − cos θ)/2 of its area, cos θ = d / 2R = 0.75.
  const double expected = (1 - 0.75) / 2;
  std::printf("buried %.4f of the surface (cap fraction %.4f); %d of %d classified points disagree\n",
              double(count) / buried.size(), expected, disagree, n);
  EXPECT_EQ(disagree, 0);
  EXPECT_NEAR(double(count) / buried.size(), expected, 0.01);

  // 20 mm apart: air between them, nothing buried.
  const TriangleMesh apart = MeshUnion(MakeIcosphere(radius, 4, ca), MakeIcosphere(radius, 4, Eigen::Vector3d(0.22, 0, 0)));
  Result<MeshSamples> t = SampleMeshSurface(apart, {.num_samples = 5000, .seed = 4});
  ASSERT_TRUE(t.ok());
  const std::vector<bool> none = SurfaceBuried(apart, t->points, t->triangles, offset);
  EXPECT_EQ(std::count(none.begin(), none.end(), true), 0);
}

// A mismatched triangle list or an empty mesh buries nothing (no crash).
TEST(WindingNumberTest, BadInputsBuryNothing) {
  const TriangleMesh sphere = MakeIcosphere(0.1, 2);
  const std::vector<Eigen::Vector3d> points = {Eigen::Vector3d(0.1, 0, 0), Eigen::Vector3d(0, 0.1, 0)};
  EXPECT_EQ(SurfaceBuried(sphere, points, {0}, 0.001), std::vector<bool>(2, false));
  EXPECT_EQ(SurfaceBuried(TriangleMesh{}, points, {0, 1}, 0.001), std::vector<bool>(2, false));
  EXPECT_EQ(SurfaceBuried(sphere, points, {0, 1 << 20}, 0.001)[1], false);
  EXPECT_EQ(WindingNumber(TriangleMesh{}).At(Eigen::Vector3d::Zero()), 0.0);
}

}  // namespace
}  // namespace holocap
