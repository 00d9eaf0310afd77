// Runs the real `holocap calibrate` on OpenCV's stereo chessboard photos
// (../shared/data/opencv-calib): the JSON has the documented fields and meets the issue #10
// targets (RMS ≤ 0.45 px, fx within 0.5 % of OpenCV's left_intrinsics.yml), cam.yaml imports
// through ImportOpenCvCalibration, the stereo baseline is ~83.5 mm, and bad input exits non-zero
// with a message saying what is missing.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <opencv2/core.hpp>

#include "calib/rig_io.h"
#include "support/test_env.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;
using nlohmann::json;

struct CommandRun {
  int exit_code;
  std::string out;
  std::string err;
};

CommandRun Holocap(const std::string& args) {
  testing::ScratchDir dir("holocap-calibrate-cli");
  const std::string bin = (testing::BinaryDir() / "bin/holocap").string();
  const std::string cmd = bin + " " + args + " >" + (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(cmd.c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, testing::ReadFile(dir / "out"), testing::ReadFile(dir / "err")};
}

std::string Dir() { return (testing::SharedDataDir() / "opencv-calib/stereo_chessboard").string(); }

std::string Images(const std::string& side) {
  std::string s;
  for (int i : {1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14}) s += " " + Dir() + "/" + side + (i < 10 ? "0" : "") + std::to_string(i) + ".jpg";
  return s;
}

TEST(CalibrateCommandTest, IntrinsicsJsonAndCamYamlMeetTheTargets) {
  testing::ScratchDir dir("holocap-calibrate-out");
  const std::string cam = (dir / "cam.yaml").string();
  const CommandRun r = Holocap("-q calibrate intrinsics --board chessboard:9x6:0.025 --json --out " + cam + Images("left"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["format"], "holocap-calibrate-intrinsics");
  for (const char* key : {"rms_px", "fx", "fy", "cx", "cy", "dist", "views_used", "views_rejected", "coverage", "views"})
    EXPECT_TRUE(j.contains(key)) << key;
  cv::FileStorage ref(Dir() + "/left_intrinsics.yml", cv::FileStorage::READ);
  cv::Mat k;
  ref["camera_matrix"] >> k;
  ASSERT_FALSE(k.empty());
  const double fx_ref = k.at<double>(0, 0);
  const double fx = j["fx"];
  std::printf("[ figures  ] holocap calibrate intrinsics: rms %.4f px, fx %.3f (ref %.3f, %.3f %%)\n",
              j["rms_px"].get<double>(), fx, fx_ref, 100 * std::abs(fx - fx_ref) / fx_ref);
  EXPECT_LE(j["rms_px"].get<double>(), 0.45);
  EXPECT_LT(std::abs(fx - fx_ref) / fx_ref, 0.005);
  EXPECT_EQ(j["views_used"], 13);
  EXPECT_EQ(j["views_rejected"], 0);
  EXPECT_EQ(j["dist"].size(), 5u);
  EXPECT_EQ(j["views"].size(), 13u);
  ASSERT_OK_AND_ASSIGN(const calib::Rig rig, calib::ImportOpenCvCalibration(cam));
  EXPECT_NEAR(rig.sensors[0].color.fx, fx, 1e-9 * fx);
  EXPECT_NEAR(rig.sensors[0].color.cy, j["cy"].get<double>(), 1e-9 * 240);
}

TEST(CalibrateCommandTest, StereoReportsTheBaseline) {
  const CommandRun r = Holocap("-q calibrate stereo --board chessboard:9x6:0.025 --json --left" + Images("left") +
                               " --right" + Images("right"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["format"], "holocap-calibrate-stereo");
  EXPECT_EQ(j["pairs_used"], 13);
  // OpenCV's stereo_calib sample, re-run in stereo_calibration_test.cc, gives 83.58 mm.
  EXPECT_NEAR(j["baseline_m"].get<double>(), 0.08358, 0.01 * 0.08358);
  EXPECT_LT(j["rms_px"].get<double>(), 1.0);
  EXPECT_TRUE(j["left"].contains("fx"));
  EXPECT_TRUE(j["right"].contains("views"));
}

TEST(CalibrateCommandTest, BadInputSaysWhatIsMissing) {
  const std::string left01 = Dir() + "/left01.jpg";
  // The same view four times: degenerate motion.
  CommandRun r = Holocap("-q calibrate intrinsics --board chessboard:9x6:0.025 " + left01 + " " + left01 + " " + left01 +
                         " " + left01);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("degenerate motion"));
  // Two views.
  r = Holocap("-q calibrate intrinsics --board chessboard:9x6:0.025 " + left01 + " " + Dir() + "/left02.jpg");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("too few views"));
  // No board: the tutorial's ChArUco photo holds no chessboard.
  const std::string charuco = (testing::SharedDataDir() / "opencv-calib/charuco_aruco/choriginal.jpg").string();
  r = Holocap("-q calibrate intrinsics --board chessboard:9x6:0.025 " + charuco + " " + charuco + " " + charuco);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("found in 0 of 3 images"));
  EXPECT_THAT(r.err, HasSubstr("choriginal.jpg: no 9x6 chessboard found"));
  // A malformed board is a usage error.
  r = Holocap("-q calibrate intrinsics --board chessboard:9x6 " + left01);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("expected 3"));
  // A missing file.
  r = Holocap("-q calibrate intrinsics --board chessboard:9x6:0.025 /nonexistent/left01.jpg");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("/nonexistent/left01.jpg: no such image file"));
}

}  // namespace
}  // namespace holocap
