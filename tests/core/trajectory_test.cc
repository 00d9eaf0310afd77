#include "core/trajectory.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <random>

#include "support/test_env.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;

// A smooth, turning hand-held path at 30 Hz.
std::vector<TimedPose> MakeTrajectory(int n) {
  std::vector<TimedPose> poses;
  for (int i = 0; i < n; ++i) {
    const double t = i / 30.0;
    TimedPose p;
    p.timestamp_s = 1000.0 + t;
    p.world_T_sensor = MakeTransform(Eigen::Vector3d(0.1 * std::sin(t), 0.5 * t, 0.05 * std::cos(2 * t)),
                                     Eigen::Vector3d(std::cos(0.3 * t), 1.5 + 0.1 * std::sin(t), std::sin(0.4 * t)));
    poses.push_back(p);
  }
  return poses;
}

TEST(TrajectoryTest, TumRoundTripKeepsPoses) {
  testing::ScratchDir dir;
  const std::vector<TimedPose> poses = MakeTrajectory(50);
  const std::string path = (dir / "t.txt").string();
  ASSERT_OK(WriteTumTrajectory(poses, path));
  ASSERT_OK_AND_ASSIGN(std::vector<TimedPose> back, ReadTumTrajectory(path));
  ASSERT_EQ(back.size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_EQ(back[i].timestamp_s, poses[i].timestamp_s);
    EXPECT_EQ(back[i].world_T_sensor.translation(), poses[i].world_T_sensor.translation());
    EXPECT_LT(RotationAngleBetween(back[i].world_T_sensor, poses[i].world_T_sensor), 1e-12);
  }
}

TEST(TrajectoryTest, ReadsCommentsAndRejectsBadLinesWithFileLineField) {
  testing::ScratchDir dir;
  const std::string path = (dir / "t.txt").string();
  testing::WriteFile(path, "# ground truth\n\n1.0 0 0 0 0 0 0 1\n2.0 1 2 3 0 0 0.70710678 0.70710678\n");
  ASSERT_OK_AND_ASSIGN(std::vector<TimedPose> poses, ReadTumTrajectory(path));
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_EQ(poses[1].world_T_sensor.translation(), Eigen::Vector3d(1, 2, 3));
  EXPECT_NEAR((poses[1].world_T_sensor.rotation() * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY()).norm(), 0, 1e-8);

  testing::WriteFile(path, "# c\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n");
  Result<std::vector<TimedPose>> r = ReadTumTrajectory(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":3: expected 8 values"));

  testing::WriteFile(path, "1.0 0 0 zero 0 0 0 1\n");
  r = ReadTumTrajectory(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":1: field 'tz'"));

  testing::WriteFile(path, "1.0 0 0 0 0 0 0 2\n");
  r = ReadTumTrajectory(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":1: quaternion"));

  EXPECT_EQ(ReadTumTrajectory((dir / "missing.txt").string()).status().code(), StatusCode::kNotFound);
}

TEST(TrajectoryTest, AssociationPairsNearestTimestampsOneToOne) {
  std::vector<TimedPose> a(3), b(4);
  a[0].timestamp_s = 1.0;
  a[1].timestamp_s = 2.0;
  a[2].timestamp_s = 3.0;
  b[0].timestamp_s = 2.005;
  b[1].timestamp_s = 0.999;
  b[2].timestamp_s = 2.001;
  b[3].timestamp_s = 3.5;  // too far
  const auto pairs = AssociateByTimestamp(a, b, 0.02);
  ASSERT_EQ(pairs.size(), 2u);
  EXPECT_EQ(pairs[0], std::make_pair(size_t{0}, size_t{1}));
  EXPECT_EQ(pairs[1], std::make_pair(size_t{1}, size_t{2}));
}

TEST(TrajectoryTest, AteOfRigidlyMovedCopyIsZero) {
  const std::vector<TimedPose> gt = MakeTrajectory(300);
  const Transform offset = MakeTransform(Eigen::Vector3d(0.3, -1.2, 2.0), Eigen::Vector3d(5, -2, 0.7));
  std::vector<TimedPose> est = gt;
  for (TimedPose& p : est) {
    p.world_T_sensor = offset * p.world_T_sensor;
    p.timestamp_s += 0.004;  // a small clock offset, inside the association window
  }
  ASSERT_OK_AND_ASSIGN(AteResult ate, ComputeAte(gt, est));
  EXPECT_EQ(ate.num_pairs, 300);
  EXPECT_LT(ate.rmse_m, 1e-9);
  EXPECT_LT(ate.max_m, 1e-9);
  // The fitted alignment is the inverse of the applied motion.
  EXPECT_LT(TranslationDistance(ate.ground_truth_T_estimate * offset, Transform::Identity()), 1e-9);
  EXPECT_LT(RotationAngleBetween(ate.ground_truth_T_estimate * offset, Transform::Identity()), 1e-9);
  ASSERT_OK_AND_ASSIGN(RpeResult rpe, ComputeRpe(gt, est));
  EXPECT_LT(rpe.translation_rmse_m, 1e-9);
  EXPECT_LT(rpe.rotation_rmse_deg, 1e-7);
}

TEST(TrajectoryTest, AteOfNoisyCopyMatchesNoiseRms) {
  const std::vector<TimedPose> gt = MakeTrajectory(3000);
  const Transform offset = MakeTransform(Eigen::Vector3d(-0.4, 0.2, 0.9), Eigen::Vector3d(1, 2, 3));
  std::mt19937 prng(17);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::vector<TimedPose> est = gt;
  double sum2 = 0;
  for (TimedPose& p : est) {
    const Eigen::Vector3d n(noise(prng), noise(prng), noise(prng));
    sum2 += n.squaredNorm();
    p.world_T_sensor.translation() += n;
    p.world_T_sensor = offset * p.world_T_sensor;
  }
  const double noise_rms = std::sqrt(sum2 / est.size());  // ≈ 0.01·√3
  ASSERT_OK_AND_ASSIGN(AteResult ate, ComputeAte(gt, est));
  // Alignment can only lower the error (it is the least-squares optimum, the true offset is one
  // candidate) and, with 6 fitted parameters against 9000 coordinates, by well under 1%.
  EXPECT_LE(ate.rmse_m, noise_rms + 1e-12);
  EXPECT_GT(ate.rmse_m, 0.99 * noise_rms);
  EXPECT_NEAR(ate.rmse_m, 0.01 * std::sqrt(3.0), 0.0005);
}

TEST(TrajectoryTest, RpeMeasuresAKnownPerFrameDrift) {
  // Each estimated step moves 1 mm further along x and turns 0.1° more about z than the truth.
  const std::vector<TimedPose> gt = MakeTrajectory(100);
  const Transform step_error = MakeTransform(Eigen::Vector3d(0, 0, 0.1 * M_PI / 180), Eigen::Vector3d(0.001, 0, 0));
  std::vector<TimedPose> est = gt;
  for (size_t i = 1; i < est.size(); ++i)
    est[i].world_T_sensor = est[i - 1].world_T_sensor * (gt[i - 1].world_T_sensor.inverse() * gt[i].world_T_sensor) *
                            step_error;
  ASSERT_OK_AND_ASSIGN(RpeResult rpe, ComputeRpe(gt, est));
  EXPECT_EQ(rpe.num_pairs, 99);
  EXPECT_NEAR(rpe.translation_rmse_m, 0.001, 1e-9);
  EXPECT_NEAR(rpe.rotation_rmse_deg, 0.1, 1e-7);
  ASSERT_OK_AND_ASSIGN(RpeResult same, ComputeRpe(gt, gt));
  EXPECT_EQ(same.translation_rmse_m, 0);
  EXPECT_LT(same.rotation_rmse_deg, 1e-9);
}

TEST(TrajectoryTest, TooFewAssociatedPosesIsInvalidArgument) {
  std::vector<TimedPose> gt = MakeTrajectory(10), est = MakeTrajectory(10);
  for (TimedPose& p : est) p.timestamp_s += 100;
  EXPECT_EQ(ComputeAte(gt, est).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ComputeRpe(gt, est).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap
