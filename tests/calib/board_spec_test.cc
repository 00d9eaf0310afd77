// BoardSpec parsing and geometry (against OpenCV's own CharucoBoard), and ChArUco detection on
// the real photo from OpenCV's aruco tutorial (../shared/data/opencv-calib/charuco_aruco).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <opencv2/aruco/charuco.hpp>

#include "calib/board_detection.h"
#include "calib/board_spec.h"
#include "support/test_env.h"

namespace holocap::calib {
namespace {

using ::testing::HasSubstr;

TEST(BoardSpecTest, ParsesChessboardAndCharuco) {
  ASSERT_OK_AND_ASSIGN(const BoardSpec c, ParseBoardSpec("chessboard:9x6:0.025"));
  EXPECT_EQ(c.kind, BoardSpec::Kind::kChessboard);
  EXPECT_EQ(c.cols, 9);
  EXPECT_EQ(c.rows, 6);
  EXPECT_DOUBLE_EQ(c.square_m, 0.025);
  EXPECT_EQ(c.NumCorners(), 54);
  EXPECT_EQ(c.ToString(), "chessboard:9x6:0.025");
  ASSERT_OK_AND_ASSIGN(const BoardSpec a, ParseBoardSpec("charuco:5x7:0.04:0.02:DICT_6X6_250"));
  EXPECT_EQ(a.kind, BoardSpec::Kind::kCharuco);
  EXPECT_EQ(a.NumCorners(), 24);
  EXPECT_DOUBLE_EQ(a.marker_m, 0.02);
  EXPECT_EQ(a.dictionary, "DICT_6X6_250");
  ASSERT_OK_AND_ASSIGN(const BoardSpec again, ParseBoardSpec(a.ToString()));
  EXPECT_EQ(again.ToString(), a.ToString());
}

TEST(BoardSpecTest, BadSpecsSayWhatIsWrong) {
  struct Case {
    const char* text;
    const char* message;
  } cases[] = {
      {"checkerboard:9x6:0.025", "unknown kind 'checkerboard'"},
      {"chessboard:9x6", "2 ':'-separated parts, expected 3"},
      {"chessboard:9by6:0.025", "size '9by6' is not COLSxROWS"},
      {"chessboard:9x6:25mm", "square size '25mm' is not a number of metres"},
      {"chessboard:9x6:-1", "must be in (0, 10] metres"},
      {"chessboard:1x6:0.025", "too small"},
      {"chessboard:7x7:0.025", "no unique orientation"},
      {"charuco:5x7:0.04:0.05:DICT_6X6_250", "smaller than the square size"},
      {"charuco:5x7:0.04:0.02:DICT_6X6_251", "unknown ArUco dictionary 'DICT_6X6_251'"},
  };
  for (const Case& c : cases) {
    const Result<BoardSpec> r = ParseBoardSpec(c.text);
    ASSERT_FALSE(r.ok()) << c.text;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_THAT(r.status().message(), HasSubstr(c.message)) << c.text;
  }
}

TEST(BoardSpecTest, CharucoObjectPointsAreOpenCvsChessboardCorners) {
  ASSERT_OK_AND_ASSIGN(const BoardSpec spec, ParseBoardSpec("charuco:5x7:0.04:0.02:DICT_6X6_250"));
  const cv::Ptr<cv::aruco::CharucoBoard> board = cv::aruco::CharucoBoard::create(
      5, 7, 0.04f, 0.02f, cv::aruco::getPredefinedDictionary(cv::aruco::DICT_6X6_250));
  const std::vector<Eigen::Vector3d> p = spec.ObjectPoints();
  ASSERT_EQ(p.size(), board->chessboardCorners.size());
  for (size_t i = 0; i < p.size(); ++i) {
    EXPECT_NEAR(p[i].x(), board->chessboardCorners[i].x, 1e-7) << i;
    EXPECT_NEAR(p[i].y(), board->chessboardCorners[i].y, 1e-7) << i;
    EXPECT_EQ(p[i].z(), 0.0);
  }
}

TEST(BoardDetectionTest, FindsAllCharucoCornersInTheTutorialPhoto) {
  const std::string photo = (testing::SharedDataDir() / "opencv-calib/charuco_aruco/choriginal.jpg").string();
  ASSERT_OK_AND_ASSIGN(const BoardSpec spec, ParseBoardSpec("charuco:5x7:0.04:0.02:DICT_6X6_250"));
  ASSERT_OK_AND_ASSIGN(const BoardDetection d, DetectBoardInFile(spec, photo));
  ASSERT_TRUE(d.found) << d.reason;
  EXPECT_EQ(d.ids.size(), 24u);
  EXPECT_EQ(d.image_width, 640);
  EXPECT_EQ(d.image_height, 480);
  // Neighbouring corner ids are one square apart in the image: 20-90 px at this distance, never 0.
  for (size_t i = 0; i + 1 < d.ids.size(); ++i) {
    if (d.ids[i + 1] != d.ids[i] + 1 || (d.ids[i] + 1) % 4 == 0) continue;
    const double step = (d.corners_px[i + 1] - d.corners_px[i]).norm();
    EXPECT_GT(step, 20) << d.ids[i];
    EXPECT_LT(step, 90) << d.ids[i];
  }
  // The wrong dictionary finds no markers and says so.
  ASSERT_OK_AND_ASSIGN(const BoardSpec wrong, ParseBoardSpec("charuco:5x7:0.04:0.02:DICT_4X4_50"));
  ASSERT_OK_AND_ASSIGN(const BoardDetection none, DetectBoardInFile(wrong, photo));
  EXPECT_FALSE(none.found);
  EXPECT_THAT(none.reason, HasSubstr("no DICT_4X4_50 markers found"));
}

TEST(BoardDetectionTest, UnreadableFilesAreNotFound) {
  ASSERT_OK_AND_ASSIGN(const BoardSpec spec, ParseBoardSpec("chessboard:9x6:0.025"));
  const Result<BoardDetection> missing = DetectBoardInFile(spec, "/nonexistent/left01.jpg");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  testing::ScratchDir dir("holocap-calib-detect");
  testing::WriteFile(dir / "junk.png", "not a png");
  const Result<BoardDetection> junk = DetectBoardInFile(spec, (dir / "junk.png").string());
  ASSERT_FALSE(junk.ok());
  EXPECT_THAT(junk.status().message(), HasSubstr("cannot decode"));
}

TEST(BoardDetectionTest, BlankImageIsARejectedViewWithAReason) {
  ASSERT_OK_AND_ASSIGN(const BoardSpec spec, ParseBoardSpec("chessboard:9x6:0.025"));
  const Image<uint8_t> blank(320, 240, 128);
  ASSERT_OK_AND_ASSIGN(const BoardDetection d, DetectBoard(spec, blank));
  EXPECT_FALSE(d.found);
  EXPECT_THAT(d.reason, HasSubstr("no 9x6 chessboard found"));
}

}  // namespace
}  // namespace holocap::calib
