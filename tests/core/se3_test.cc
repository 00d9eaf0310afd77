#include "core/se3.h"

#include <gtest/gtest.h>

#include <random>

namespace holocap {
namespace {

// Invariants over a fixed list of rotations, Sophus-style, including the awkward angles.
TEST(Se3Test, ExpOfLogIsIdentityOnFixedRotations) {
  const std::vector<Eigen::Vector3d> omegas = {
      {0, 0, 0}, {1e-9, 0, 0}, {0.3, -0.2, 0.1}, {0, M_PI / 2, 0}, {M_PI - 1e-6, 0, 0},
      {0, 0, M_PI}, {2.0, 1.0, -0.5}, {-1e-5, 2e-5, 3e-5}};
  for (const Eigen::Vector3d& w : omegas) {
    const Eigen::Matrix3d r = So3Exp(w);
    EXPECT_LT((r * r.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_NEAR(r.determinant(), 1.0, 1e-12);
    EXPECT_LT((So3Exp(So3Log(r)) - r).norm(), 1e-9) << w.transpose();
  }
}

TEST(Se3Test, ExpMatchesEigenAngleAxis) {
  std::mt19937 prng(5);
  std::normal_distribution<double> n(0, 1);
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector3d w(n(prng), n(prng), n(prng));
    const Eigen::Matrix3d expected = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    EXPECT_LT((So3Exp(w) - expected).norm(), 1e-12);
  }
}

TEST(Se3Test, RowMajorRoundTripAndRigidity) {
  const Transform t = MakeTransform({0.1, 0.2, -0.3}, {1.0, -2.0, 0.5});
  const std::array<double, 16> m = TransformToRowMajor(t);
  EXPECT_DOUBLE_EQ(m[3], 1.0);   // tx is the 4th number of the first row
  EXPECT_DOUBLE_EQ(m[15], 1.0);
  const Transform back = TransformFromRowMajor(m);
  EXPECT_LT((back.matrix() - t.matrix()).norm(), 1e-15);
  EXPECT_TRUE(IsRigid(back.matrix()));
  Eigen::Matrix4d scaled = t.matrix();
  scaled.topLeftCorner<3, 3>() *= 1.01;
  EXPECT_FALSE(IsRigid(scaled));
}

TEST(Se3Test, FrameCompositionFollowsNames) {
  const Transform world_T_depth = MakeTransform({0, 0.5, 0}, {0, 1.5, -2});
  const Transform depth_T_color = MakeTransform({0, 0, 0.1}, {-0.032, 0, 0});
  const Eigen::Vector3d p_color(0.1, 0.2, 1.0);
  const Eigen::Vector3d via_depth = world_T_depth * (depth_T_color * p_color);
  EXPECT_LT((via_depth - (world_T_depth * depth_T_color) * p_color).norm(), 1e-12);
  EXPECT_NEAR(RotationAngleBetween(world_T_depth, world_T_depth * depth_T_color), 0.1, 1e-12);
}

}  // namespace
}  // namespace holocap
