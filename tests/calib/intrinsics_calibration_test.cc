// CalibrateIntrinsics on OpenCV's real left/right chessboard photos (../shared/data/opencv-calib,
// issue #10 targets: RMS ≤ 0.45 px, fx within 0.5 % of the reference intrinsics of OpenCV's
// calibration sample), the cam.yaml round trip through ImportOpenCvCalibration, and bad input
// (no board, too few views, degenerate motion) giving errors that say what is missing.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <opencv2/core.hpp>

#include "calib/board_detection.h"
#include "calib/intrinsics_calibration.h"
#include "calib/rig_io.h"
#include "support/test_env.h"

namespace holocap::calib {
namespace {

using ::testing::HasSubstr;

std::filesystem::path StereoDir() { return testing::SharedDataDir() / "opencv-calib" / "stereo_chessboard"; }

std::vector<std::string> Images(const std::string& side) {
  std::vector<std::string> files;
  for (int i = 1; i <= 14; ++i) {
    if (i == 10) continue;  // there is no #10 upstream
    files.push_back((StereoDir() / fmt::format("{}{:02d}.jpg", side, i)).string());
  }
  return files;
}

std::vector<BoardView> Detect(const BoardSpec& board, const std::vector<std::string>& files) {
  std::vector<BoardView> views;
  for (const std::string& f : files) {
    Result<BoardDetection> d = DetectBoardInFile(board, f);
    EXPECT_TRUE(d.ok()) << d.status().ToString();
    if (d.ok()) views.push_back({std::filesystem::path(f).filename().string(), *d});
  }
  return views;
}

// The reference: camera_matrix of left_intrinsics.yml, written by OpenCV's calibration sample.
double ReferenceLeftFx() {
  cv::FileStorage fs((StereoDir() / "left_intrinsics.yml").string(), cv::FileStorage::READ);
  cv::Mat k;
  fs["camera_matrix"] >> k;
  return k.empty() ? 0.0 : k.at<double>(0, 0);
}

class RealChessboardTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    board_ = new BoardSpec(*ParseBoardSpec("chessboard:9x6:0.025"));
    left_ = new std::vector<BoardView>(Detect(*board_, Images("left")));
  }
  static void TearDownTestSuite() {
    delete board_;
    delete left_;
  }
  static BoardSpec* board_;
  static std::vector<BoardView>* left_;
};
BoardSpec* RealChessboardTest::board_ = nullptr;
std::vector<BoardView>* RealChessboardTest::left_ = nullptr;

TEST_F(RealChessboardTest, FindsTheBoardInEveryLeftImage) {
  ASSERT_EQ(left_->size(), 13u);
  for (const BoardView& v : *left_) {
    EXPECT_TRUE(v.detection.found) << v.name << ": " << v.detection.reason;
    EXPECT_EQ(v.detection.corners_px.size(), 54u) << v.name;
    EXPECT_EQ(v.detection.image_width, 640);
    EXPECT_EQ(v.detection.image_height, 480);
  }
}

TEST_F(RealChessboardTest, LeftCameraMatchesOpenCvsReference) {
  const double fx_ref = ReferenceLeftFx();
  ASSERT_GT(fx_ref, 500);
  // The reference's own setting (CALIB_FIX_ASPECT_RATIO) and our default (fx, fy free).
  for (bool fix_aspect : {true, false}) {
    SCOPED_TRACE(fix_aspect ? "fix_aspect_ratio" : "default");
    ASSERT_OK_AND_ASSIGN(const IntrinsicsCalibration c,
                         CalibrateIntrinsics(*board_, *left_, {.fix_aspect_ratio = fix_aspect}));
    const double fx_error = std::abs(c.camera.fx - fx_ref) / fx_ref;
    const double fy_error = std::abs(c.camera.fy - fx_ref) / fx_ref;
    std::printf("[ figures  ] left %s: rms %.4f px, fx %.3f fy %.3f (ref %.3f: %.3f %% / %.3f %%), cx %.2f cy %.2f, "
                "k1 %.4f, tilt spread %.1f deg, coverage %.2f (border %.2f)\n",
                fix_aspect ? "fix-aspect" : "default", c.rms_px, c.camera.fx, c.camera.fy, fx_ref, 100 * fx_error,
                100 * fy_error, c.camera.cx, c.camera.cy, c.camera.distortion.k[0], c.tilt_spread_deg,
                c.coverage.cells_fraction, c.coverage.border_fraction);
    EXPECT_LE(c.rms_px, 0.45);
    EXPECT_LT(fx_error, 0.005);
    EXPECT_LT(fy_error, 0.005);
    EXPECT_EQ(c.views_used, 13);
    EXPECT_EQ(c.views_rejected, 0);
    // Per-view errors combine to the overall RMS (54 corners in every view).
    double sum_sq = 0;
    for (const ViewResult& v : c.views) {
      EXPECT_TRUE(v.used);
      EXPECT_GT(v.rms_px, 0);
      sum_sq += v.rms_px * v.rms_px;
    }
    EXPECT_NEAR(std::sqrt(sum_sq / c.views.size()), c.rms_px, 1e-6);
    // Every used view's pose reprojects its corners to within a few pixels.
    for (size_t i = 0; i < c.views.size(); ++i) {
      const std::vector<Eigen::Vector3d> object = board_->ObjectPoints();
      double worst = 0;
      for (size_t k = 0; k < object.size(); ++k) {
        const Eigen::Vector2d uv = c.camera.Project(c.views[i].camera_T_board * object[k]);
        worst = std::max(worst, (uv - (*left_)[i].detection.corners_px[k]).norm());
      }
      // left02.jpg, the most tilted view, has one corner 5.3 px off (its RMS is the largest in
      // OpenCV's reference too); a wrong pose would be tens of pixels off.
      EXPECT_LT(worst, 6.0) << c.views[i].name;
      EXPECT_NEAR(worst, c.views[i].max_residual_px, 1e-3) << c.views[i].name;
    }
    EXPECT_GT(c.tilt_spread_deg, 20);
    EXPECT_GT(c.coverage.cells_fraction, 0.5);
    EXPECT_LT(c.fx_std_px, 0.01 * c.camera.fx);
  }
}

TEST_F(RealChessboardTest, CamYamlImportsThroughImportOpenCvCalibration) {
  ASSERT_OK_AND_ASSIGN(const IntrinsicsCalibration c, CalibrateIntrinsics(*board_, *left_));
  testing::ScratchDir dir("holocap-calib-yaml");
  const std::string path = (dir / "cam.yaml").string();
  ASSERT_OK(SaveOpenCvIntrinsics(c, *board_, path));
  ASSERT_OK_AND_ASSIGN(const Rig rig, ImportOpenCvCalibration(path));
  ASSERT_EQ(rig.sensors.size(), 1u);
  const CameraModel& m = rig.sensors[0].color;
  EXPECT_EQ(m.width, 640);
  EXPECT_EQ(m.height, 480);
  // cv::FileStorage writes doubles with 16 significant digits.
  EXPECT_NEAR(m.fx, c.camera.fx, 1e-9 * c.camera.fx);
  EXPECT_NEAR(m.fy, c.camera.fy, 1e-9 * c.camera.fy);
  EXPECT_NEAR(m.cx, c.camera.cx, 1e-9 * c.camera.cx);
  EXPECT_NEAR(m.cy, c.camera.cy, 1e-9 * c.camera.cy);
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(m.distortion.k[i], c.camera.distortion.k[i], 1e-12) << i;
  // And OpenCV reads it back too.
  cv::FileStorage fs(path, cv::FileStorage::READ);
  ASSERT_TRUE(fs.isOpened());
  EXPECT_NEAR(static_cast<double>(fs["avg_reprojection_error"]), c.rms_px, 1e-12);
  cv::Mat per_view;
  fs["per_view_reprojection_errors"] >> per_view;
  EXPECT_EQ(per_view.rows, 13);
}

TEST_F(RealChessboardTest, WrongBoardSizeRejectsEveryViewAndSaysWhy) {
  ASSERT_OK_AND_ASSIGN(const BoardSpec wrong, ParseBoardSpec("chessboard:10x7:0.025"));  // squares, not inner corners
  std::vector<BoardView> views = Detect(wrong, {Images("left")[0], Images("left")[1], Images("left")[2]});
  ASSERT_EQ(views.size(), 3u);
  for (const BoardView& v : views) {
    EXPECT_FALSE(v.detection.found);
    EXPECT_THAT(v.detection.reason, HasSubstr("no 10x7 chessboard found"));
    EXPECT_THAT(v.detection.reason, HasSubstr("inner corners"));
  }
  const Result<IntrinsicsCalibration> r = CalibrateIntrinsics(wrong, views);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("too few views"));
  EXPECT_THAT(r.status().message(), HasSubstr("found in 0 of 3 images"));
  EXPECT_THAT(r.status().message(), HasSubstr("left01.jpg: no 10x7 chessboard found"));
}

TEST_F(RealChessboardTest, TooFewViewsIsAnError) {
  const std::vector<BoardView> two(left_->begin(), left_->begin() + 2);
  const Result<IntrinsicsCalibration> r = CalibrateIntrinsics(*board_, two);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("too few views"));
  EXPECT_THAT(r.status().message(), HasSubstr("found in 2 of 2 images, at least 3 are needed"));
}

TEST_F(RealChessboardTest, TheSameViewOverAndOverIsDegenerate) {
  const std::vector<BoardView> same(6, (*left_)[0]);
  const Result<IntrinsicsCalibration> r = CalibrateIntrinsics(*board_, same);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("degenerate motion"));
  EXPECT_THAT(r.status().message(), HasSubstr("same orientation in all 6 views"));
  EXPECT_THAT(r.status().message(), HasSubstr("tilt the board"));
}

TEST_F(RealChessboardTest, AViewOfAnotherSizeIsRejectedNotFatal) {
  std::vector<BoardView> views = *left_;
  views[3].detection.image_width = 1280;
  views[3].detection.image_height = 960;
  ASSERT_OK_AND_ASSIGN(const IntrinsicsCalibration c, CalibrateIntrinsics(*board_, views));
  EXPECT_EQ(c.views_used, 12);
  EXPECT_EQ(c.views_rejected, 1);
  EXPECT_FALSE(c.views[3].used);
  EXPECT_THAT(c.views[3].reason, HasSubstr("1280x960"));
}

TEST(CoverageTest, CountsCornersPerCellAndNamesEmptyRegions) {
  BoardView v;
  v.detection.found = true;
  v.detection.image_width = 800;
  v.detection.image_height = 600;
  v.detection.ids = {0, 1};
  v.detection.corners_px = {{10, 10}, {790, 590}};  // top-left and bottom-right cells
  const CoverageReport c = ComputeCoverage({v}, 800, 600, 4, 3);
  ASSERT_EQ(c.counts.size(), 12u);
  EXPECT_EQ(c.counts[0], 1);
  EXPECT_EQ(c.counts[11], 1);
  EXPECT_DOUBLE_EQ(c.cells_fraction, 2.0 / 12);
  EXPECT_DOUBLE_EQ(c.border_fraction, 2.0 / 10);
  EXPECT_EQ(c.empty_regions.size(), 7u);
  EXPECT_THAT(c.empty_regions, ::testing::Not(::testing::Contains("top-left")));
  EXPECT_THAT(c.empty_regions, ::testing::Contains("centre"));
}

}  // namespace
}  // namespace holocap::calib
