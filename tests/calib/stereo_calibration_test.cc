// CalibrateStereo on OpenCV's real left/right chessboard pairs (../shared/data/opencv-calib): our
// pipeline (each camera's CalibrateIntrinsics, then the extrinsics with the intrinsics fixed) gives
// the baseline of OpenCV's stereo_calib sample, re-run here with that sample's own detection,
// flags and initialisation, within 1 % (issue #10). Bad pairs are rejected with their reason.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/board_detection.h"
#include "calib/intrinsics_calibration.h"
#include "calib/stereo_calibration.h"
#include "support/test_env.h"

namespace holocap::calib {
namespace {

using ::testing::HasSubstr;

std::filesystem::path StereoDir() { return testing::SharedDataDir() / "opencv-calib" / "stereo_chessboard"; }

std::vector<int> Indices() { return {1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14}; }  // no #10 upstream

std::string Image(const char* side, int i) { return (StereoDir() / fmt::format("{}{:02d}.jpg", side, i)).string(); }

std::vector<BoardView> Detect(const BoardSpec& board, const char* side) {
  std::vector<BoardView> views;
  for (int i : Indices()) {
    Result<BoardDetection> d = DetectBoardInFile(board, Image(side, i));
    EXPECT_TRUE(d.ok()) << d.status().ToString();
    views.push_back({fmt::format("{}{:02d}.jpg", side, i), d.ok() ? *d : BoardDetection{}});
  }
  return views;
}

// OpenCV 4.6's samples/cpp/stereo_calib.cpp, restated: its corner detection and refinement, its
// initCameraMatrix2D start and its stereoCalibrate flags (shared focal length, no tangential
// distortion, the rational model with k3..k5 fixed). Square size 25 mm instead of its 1 "square".
struct Reference {
  double baseline_m = 0;
  double rms_px = 0;
  double fx = 0;
};

Reference RunStereoCalibSample() {
  const cv::Size pattern(9, 6);
  std::vector<std::vector<cv::Point2f>> points[2];
  std::vector<std::vector<cv::Point3f>> object;
  cv::Size size;
  for (int i : Indices()) {
    std::vector<cv::Point2f> corners[2];
    bool ok = true;
    for (int s = 0; s < 2; ++s) {
      const cv::Mat img = cv::imread(Image(s == 0 ? "left" : "right", i), cv::IMREAD_GRAYSCALE);
      size = img.size();
      ok = ok && cv::findChessboardCorners(img, pattern, corners[s],
                                           cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE);
      if (!ok) break;
      cv::cornerSubPix(img, corners[s], cv::Size(11, 11), cv::Size(-1, -1),
                       cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 30, 0.01));
    }
    if (!ok) continue;
    points[0].push_back(corners[0]);
    points[1].push_back(corners[1]);
    std::vector<cv::Point3f> op;
    for (int y = 0; y < pattern.height; ++y)
      for (int x = 0; x < pattern.width; ++x) op.emplace_back(x * 0.025f, y * 0.025f, 0.0f);
    object.push_back(op);
  }
  cv::Mat k[2], d[2], r, t, e, f;
  k[0] = cv::initCameraMatrix2D(object, points[0], size, 0);
  k[1] = cv::initCameraMatrix2D(object, points[1], size, 0);
  Reference ref;
  ref.rms_px = cv::stereoCalibrate(
      object, points[0], points[1], k[0], d[0], k[1], d[1], size, r, t, e, f,
      cv::CALIB_FIX_ASPECT_RATIO + cv::CALIB_ZERO_TANGENT_DIST + cv::CALIB_USE_INTRINSIC_GUESS +
          cv::CALIB_SAME_FOCAL_LENGTH + cv::CALIB_RATIONAL_MODEL + cv::CALIB_FIX_K3 + cv::CALIB_FIX_K4 +
          cv::CALIB_FIX_K5,
      cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-5));
  ref.baseline_m = cv::norm(t);
  ref.fx = k[0].at<double>(0, 0);
  return ref;
}

TEST(StereoCalibrationTest, BaselineMatchesOpenCvsStereoCalibSample) {
  ASSERT_OK_AND_ASSIGN(const BoardSpec board, ParseBoardSpec("chessboard:9x6:0.025"));
  const std::vector<BoardView> left = Detect(board, "left");
  const std::vector<BoardView> right = Detect(board, "right");
  ASSERT_OK_AND_ASSIGN(const IntrinsicsCalibration l, CalibrateIntrinsics(board, left));
  ASSERT_OK_AND_ASSIGN(const IntrinsicsCalibration r, CalibrateIntrinsics(board, right));
  ASSERT_OK_AND_ASSIGN(const StereoCalibration s, CalibrateStereo(board, left, right, l.camera, r.camera));
  const Reference ref = RunStereoCalibSample();
  const double error = std::abs(s.baseline_m - ref.baseline_m) / ref.baseline_m;
  const Eigen::Vector3d t = s.right_T_left.translation();
  std::printf("[ figures  ] left rms %.4f px fx %.3f; right rms %.4f px fx %.3f; stereo rms %.4f px over %d pairs, "
              "baseline %.3f mm, T (%.2f, %.2f, %.2f) mm; stereo_calib sample: baseline %.3f mm, rms %.4f px, fx %.3f; "
              "baseline error %.3f %%\n",
              l.rms_px, l.camera.fx, r.rms_px, r.camera.fx, s.rms_px, s.pairs_used, 1e3 * s.baseline_m, 1e3 * t.x(),
              1e3 * t.y(), 1e3 * t.z(), 1e3 * ref.baseline_m, ref.rms_px, ref.fx, 100 * error);
  EXPECT_EQ(s.pairs_used, 13);
  EXPECT_TRUE(s.rejected.empty());
  EXPECT_LT(error, 0.01);
  // The right camera sits to the right of the left one (x_r = R x_l + T with T mostly along −x),
  // the two optical axes nearly parallel.
  EXPECT_LT(t.x(), 0);
  EXPECT_GT(std::abs(t.x()), 0.9 * t.norm());
  EXPECT_LT(Eigen::AngleAxisd(s.right_T_left.linear()).angle(), 0.1);
  EXPECT_LT(s.rms_px, 1.0);
  ASSERT_EQ(s.pair_rms_px.size(), 13u);
  // Fixed intrinsics come back unchanged.
  EXPECT_EQ(s.left.fx, l.camera.fx);
  EXPECT_EQ(s.right.cy, r.camera.cy);
  // The YAML names the sample's keys.
  const std::string yaml = StereoToOpenCvYaml(s);
  for (const char* key : {"M1:", "D1:", "M2:", "D2:", "R:", "T:", "baseline_m:"}) EXPECT_THAT(yaml, HasSubstr(key));
}

TEST(StereoCalibrationTest, UnpairedAndMissingViewsSayWhatIsMissing) {
  ASSERT_OK_AND_ASSIGN(const BoardSpec board, ParseBoardSpec("chessboard:9x6:0.025"));
  std::vector<BoardView> left = Detect(board, "left");
  std::vector<BoardView> right = Detect(board, "right");
  const CameraModel cam = CameraModel::Pinhole(640, 480, 535, 535, 320, 240);
  std::vector<BoardView> fewer(right.begin(), right.end() - 1);
  const Result<StereoCalibration> unpaired = CalibrateStereo(board, left, fewer, cam, cam);
  ASSERT_FALSE(unpaired.ok());
  EXPECT_THAT(unpaired.status().message(), HasSubstr("13 left and 12 right images"));
  for (size_t i = 2; i < right.size(); ++i) right[i].detection = {.found = false, .reason = "no 9x6 chessboard found"};
  const Result<StereoCalibration> few = CalibrateStereo(board, left, right, cam, cam);
  ASSERT_FALSE(few.ok());
  EXPECT_THAT(few.status().message(), HasSubstr("too few pairs"));
  EXPECT_THAT(few.status().message(), HasSubstr("both images of 2 of 13 pairs"));
  EXPECT_THAT(few.status().message(), HasSubstr("left03.jpg+right03.jpg: right03.jpg: no 9x6 chessboard found"));
}

}  // namespace
}  // namespace holocap::calib
