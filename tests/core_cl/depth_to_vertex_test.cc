#include "core/cl/depth_to_vertex.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <random>

#include "core_cl/core_cl_kernels.h"
#include "reference/depth_to_vertex.h"
#include "support/test_env.h"
#include "support/tolerances.h"

namespace holocap::cl {
namespace {

class DepthToVertexTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(Context ctx, Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels()}));
    ASSERT_OK(registry_->WarmUp());
  }

  // Compares the kernel against the independent double-precision reference.
  void ExpectMatchesReference(const DepthImage& depth, const CameraModel& cam, double min_m, double max_m) {
    ASSERT_OK_AND_ASSIGN(Image<Float4> ours,
                         DepthToVertex(*registry_, depth, cam, {.min_depth_m = min_m, .max_depth_m = max_m}));
    std::vector<Eigen::Vector3d> ref;
    std::vector<bool> valid;
    reference::DepthToVertex(depth, {cam.fx, cam.fy, cam.cx, cam.cy}, min_m, max_m, &ref, &valid);
    size_t n_valid = 0;
    double worst = 0;
    for (size_t i = 0; i < ref.size(); ++i) {
      const Float4& v = ours.pixels()[i];
      if (!valid[i]) {
        EXPECT_EQ(v.w, 0.0f) << "pixel " << i << " should be invalid";
        continue;
      }
      ++n_valid;
      ASSERT_EQ(v.w, 1.0f) << "pixel " << i << " should be valid";
      const double err = (Eigen::Vector3d(v.x, v.y, v.z) - ref[i]).norm() / ref[i].norm();
      worst = std::max(worst, err);
    }
    EXPECT_GT(n_valid, 0u);
    EXPECT_LT(worst, testing::kFloatRelative) << "worst relative error over " << n_valid << " pixels";
  }

  std::unique_ptr<ProgramRegistry> registry_;
};

TEST_F(DepthToVertexTest, MatchesReferenceOnRandomDepth) {
  const CameraModel cam = CameraModel::Pinhole(640, 576, 504.0, 504.0, 320.0, 288.0);
  for (int seed : {1, 2, 3}) {
    std::mt19937 prng(seed);
    std::uniform_int_distribution<int> count(0, 6000);
    DepthImage depth{Image<uint16_t>(640, 576), 0.001};
    for (uint16_t& c : depth.counts.pixels()) c = static_cast<uint16_t>(count(prng) < 300 ? 0 : count(prng));
    ExpectMatchesReference(depth, cam, 0.25, 5.0);
  }
}

TEST_F(DepthToVertexTest, MatchesReferenceOnOddSizeAndTumUnits) {
  const CameraModel cam = CameraModel::Pinhole(37, 23, 30.5, 31.0, 18.2, 11.7);
  std::mt19937 prng(9);
  std::uniform_int_distribution<int> count(1, 40000);
  DepthImage depth{Image<uint16_t>(37, 23), 1.0 / 5000.0};
  for (uint16_t& c : depth.counts.pixels()) c = static_cast<uint16_t>(count(prng));
  ExpectMatchesReference(depth, cam, 0.0, 1e30);
}

TEST_F(DepthToVertexTest, MatchesReferenceOnRealKinectFrame) {
  const auto path = testing::SharedDataDir() / "7scenes-redkitchen/frames/frame-000000.depth.png";
  const cv::Mat png = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(png.empty()) << "cannot read " << path;
  ASSERT_EQ(png.type(), CV_16UC1);
  DepthImage depth{Image<uint16_t>(png.cols, png.rows), 0.001};
  for (int y = 0; y < png.rows; ++y)
    for (int x = 0; x < png.cols; ++x) {
      const uint16_t c = png.at<uint16_t>(y, x);
      depth.counts.at(x, y) = c == 65535 ? 0 : c;  // 7-Scenes marks invalid depth with 65535
    }
  ExpectMatchesReference(depth, CameraModel::Pinhole(640, 480, 585, 585, 320, 240), 0.1, 8.0);
}

TEST_F(DepthToVertexTest, RejectsDistortedCameraAndSizeMismatch) {
  DepthImage depth{Image<uint16_t>(64, 48, 1000), 0.001};
  const CameraModel distorted = CameraModel::Pinhole(64, 48, 50, 50, 32, 24, Distortion::BrownConrady(0.1, 0, 0, 0, 0));
  EXPECT_EQ(DepthToVertex(*registry_, depth, distorted).status().code(), StatusCode::kInvalidArgument);
  const CameraModel wrong = CameraModel::Pinhole(640, 480, 50, 50, 32, 24);
  EXPECT_EQ(DepthToVertex(*registry_, depth, wrong).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::cl
