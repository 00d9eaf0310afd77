#include "core/camera_model.h"

#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <random>

#include "support/test_env.h"
#include "support/tolerances.h"

namespace holocap {
namespace {

CameraModel Kinect() {  // an Azure-Kinect-like depth camera with real-world distortion
  return CameraModel::Pinhole(640, 576, 504.2, 503.8, 321.5, 289.1,
                              Distortion::BrownConrady(0.091, -0.241, 0.0011, -0.0007, 0.098));
}

TEST(CameraModelTest, PinholeProjectUnprojectRoundTrips) {
  const CameraModel cam = CameraModel::Pinhole(640, 480, 585, 585, 320, 240);
  std::mt19937 prng(1);
  std::uniform_real_distribution<double> u(0, 639), v(0, 479), z(0.3, 6.0);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector2d px(u(prng), v(prng));
    const double depth = z(prng);
    const Eigen::Vector3d p = cam.Unproject(px, depth);
    EXPECT_NEAR(p.z(), depth, 1e-12);
    EXPECT_LT((cam.Project(p) - px).norm(), testing::kRoundTripPx);
  }
}

TEST(CameraModelTest, DistortedProjectUnprojectRoundTrips) {
  const CameraModel cam = Kinect();
  std::mt19937 prng(2);
  std::uniform_real_distribution<double> u(0, 639), v(0, 575), z(0.25, 5.0);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector2d px(u(prng), v(prng));
    const Eigen::Vector3d p = cam.Unproject(px, z(prng));
    EXPECT_LT((cam.Project(p) - px).norm(), testing::kRoundTripPx) << px.transpose();
  }
}

TEST(CameraModelTest, UndistortInvertsDistort) {
  const CameraModel cam = Kinect();
  std::mt19937 prng(3);
  std::uniform_real_distribution<double> xy(-0.6, 0.6);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector2d p(xy(prng), xy(prng));
    EXPECT_LT((cam.Undistort(cam.Distort(p)) - p).norm(), testing::kUndistortNormalised);
    EXPECT_LT((cam.Distort(cam.Undistort(p)) - p).norm(), testing::kUndistortNormalised);
  }
}

TEST(CameraModelTest, ProjectAgreesWithOpenCv) {
  const CameraModel cam = Kinect();
  std::mt19937 prng(4);
  std::uniform_real_distribution<double> xy(-1.0, 1.0), z(0.5, 4.0);
  std::vector<cv::Point3d> points;
  for (int i = 0; i < 200; ++i) {
    const double depth = z(prng);
    points.emplace_back(xy(prng) * 0.5 * depth, xy(prng) * 0.5 * depth, depth);
  }
  const cv::Matx33d k(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  const std::vector<double> dist(cam.distortion.k.begin(), cam.distortion.k.end());
  std::vector<cv::Point2d> projected;
  cv::projectPoints(points, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), k, dist, projected);
  for (size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector2d ours = cam.Project({points[i].x, points[i].y, points[i].z});
    EXPECT_NEAR(ours.x(), projected[i].x, 1e-9);
    EXPECT_NEAR(ours.y(), projected[i].y, 1e-9);
  }
}

TEST(CameraModelTest, UndistortMapAgreesWithOpenCv) {
  const CameraModel cam = Kinect();
  const CameraModel target = CameraModel::Pinhole(640, 576, 480, 480, 320, 288);
  const UndistortMap ours = cam.BuildUndistortMap(target);
  const cv::Matx33d k(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  const cv::Matx33d new_k(target.fx, 0, target.cx, 0, target.fy, target.cy, 0, 0, 1);
  const std::vector<double> dist(cam.distortion.k.begin(), cam.distortion.k.end());
  cv::Mat map_x, map_y;
  cv::initUndistortRectifyMap(k, dist, cv::noArray(), new_k, cv::Size(640, 576), CV_32FC1, map_x, map_y);
  double max_err = 0;
  for (int y = 0; y < 576; ++y)
    for (int x = 0; x < 640; ++x)
      max_err = std::max({max_err, double(std::abs(ours.map_x.at(x, y) - map_x.at<float>(y, x))),
                          double(std::abs(ours.map_y.at(x, y) - map_y.at<float>(y, x)))});
  EXPECT_LT(max_err, 1e-3) << "pixels";
}

TEST(CameraModelTest, RemapDepthNearestKeepsCountsUnblended) {
  const CameraModel cam = Kinect();
  DepthImage depth{Image<uint16_t>(640, 576), 0.001};
  for (int y = 0; y < 576; ++y)
    for (int x = 0; x < 640; ++x) depth.counts.at(x, y) = x < 320 ? 1000 : 2000;
  const DepthImage out = RemapDepthNearest(depth, cam.BuildUndistortMap());
  for (int y = 0; y < 576; ++y)
    for (int x = 0; x < 640; ++x) {
      const uint16_t c = out.counts.at(x, y);
      EXPECT_TRUE(c == 0 || c == 1000 || c == 2000);
    }
  EXPECT_EQ(out.counts.at(100, 288), 1000);
  EXPECT_EQ(out.counts.at(500, 288), 2000);
}

TEST(CameraModelTest, ValidateRejectsBadIntrinsics) {
  EXPECT_EQ(CameraModel::Pinhole(0, 480, 500, 500, 320, 240).Validate().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(CameraModel::Pinhole(640, 480, -5, 500, 320, 240).Validate().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(CameraModel::Pinhole(640, 480, 500, 500, NAN, 240).Validate().code(), StatusCode::kInvalidArgument);
  EXPECT_OK(Kinect().Validate());
}

}  // namespace
}  // namespace holocap
