// Runs the real `holocap calibrate` on OpenCV's stereo chessboard photos
// (../shared/data/opencv-calib): the JSON has the documented fields and meets the issue #10
// targets (RMS ≤ 0.45 px, fx within 0.5 % of OpenCV's left_intrinsics.yml), cam.yaml imports
// through ImportOpenCvCalibration, the stereo baseline is ~83.5 mm, and bad input exits non-zero
// with a message saying what is missing. `calibrate rig` on a simulated 8-bar take of a ChArUco
// board (the studio simulator with capture/simulator/board_subject.h) recovers every bar's pose
// and a 1 % depth scale error.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <opencv2/aruco/charuco.hpp>
#include <opencv2/core.hpp>
#include <random>

#include "calib/board_detection.h"
#include "calib/rig_io.h"
#include "capture/simulator/simulate_sequence.h"
#include "capture/simulator/studio_simulator.h"
#include "support/test_env.h"
#include "capture/simulator/board_subject.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;
using nlohmann::json;

using testing::CommandRun;
using testing::RunHolocap;

std::string Dir() { return (testing::SharedDataDir() / "opencv-calib/stereo_chessboard").string(); }

std::string Images(const std::string& side) {
  std::string s;
  for (int i : {1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14}) s += " " + Dir() + "/" + side + (i < 10 ? "0" : "") + std::to_string(i) + ".jpg";
  return s;
}

TEST(CalibrateCommandTest, IntrinsicsJsonAndCamYamlMeetTheTargets) {
  testing::ScratchDir dir("holocap-calibrate-out");
  const std::string cam = (dir / "cam.yaml").string();
  const CommandRun r = RunHolocap(
      "-q calibrate intrinsics --board chessboard:9x6:0.025 --json --out " + cam + Images("left"));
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
  const CommandRun r = RunHolocap("-q calibrate stereo --board chessboard:9x6:0.025 --json --left" + Images("left") +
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
  CommandRun r = RunHolocap(
      "-q calibrate intrinsics --board chessboard:9x6:0.025 " + left01 + " " + left01 + " " + left01 +
                         " " + left01);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("degenerate motion"));
  // Two views.
  r = RunHolocap("-q calibrate intrinsics --board chessboard:9x6:0.025 " + left01 + " " + Dir() + "/left02.jpg");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("too few views"));
  // No board: the tutorial's ChArUco photo holds no chessboard.
  const std::string charuco = (testing::SharedDataDir() / "opencv-calib/charuco_aruco/choriginal.jpg").string();
  r = RunHolocap("-q calibrate intrinsics --board chessboard:9x6:0.025 " + charuco + " " + charuco + " " + charuco);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("found in 0 of 3 images"));
  EXPECT_THAT(r.err, HasSubstr("choriginal.jpg: no 9x6 chessboard found"));
  // A malformed board is a usage error.
  r = RunHolocap("-q calibrate intrinsics --board chessboard:9x6 " + left01);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("expected 3"));
  // A missing file.
  r = RunHolocap("-q calibrate intrinsics --board chessboard:9x6:0.025 /nonexistent/left01.jpg");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("/nonexistent/left01.jpg: no such image file"));
}

TEST(CalibrateCommandTest, ExportAndImportKalibrAndOpenCv) {
  const std::string rig_path = (testing::SourceDir() / "configs/rig/studio8.yaml").string();
  ASSERT_OK_AND_ASSIGN(const calib::Rig rig, calib::LoadRig(rig_path));
  testing::ScratchDir dir("holocap-calibrate-export");
  const std::string camchain = (dir / "camchain.yaml").string(), cam = (dir / "bar3.yaml").string();
  CommandRun r = RunHolocap("-q calibrate export --rig " + rig_path + " --format kalibr --out " + camchain);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_OK_AND_ASSIGN(const calib::Rig kalibr, calib::ImportKalibrCamchain(camchain));
  ASSERT_EQ(kalibr.sensors.size(), rig.sensors.size());
  const Transform c0_T_world = rig.sensors[0].world_T_color().inverse();
  for (size_t i = 0; i < rig.sensors.size(); ++i)
    EXPECT_LT((kalibr.sensors[i].world_T_depth.matrix() - (c0_T_world * rig.sensors[i].world_T_color()).matrix())
                  .cwiseAbs()
                  .maxCoeff(),
              1e-9)
        << i;
  r = RunHolocap(
      "-q calibrate export --rig " + rig_path + " --format opencv --sensor bar3 --camera depth --out " + cam);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_OK_AND_ASSIGN(const calib::Rig one, calib::ImportOpenCvCalibration(cam, {.sensor_id = "bar3"}));
  EXPECT_EQ(one.sensors[0].depth.fx, rig.sensors[3].depth.fx);
  EXPECT_LT((one.sensors[0].world_T_depth.matrix() - rig.sensors[3].world_T_depth.matrix()).cwiseAbs().maxCoeff(), 1e-9);
  r = RunHolocap("-q calibrate export --rig " + rig_path + " --format opencv --sensor nope --out " + cam);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("no sensor 'nope'"));

  // And back: `calibrate import` writes the same rigs the library importers give.
  const std::string from_kalibr = (dir / "from-kalibr.yaml").string(), from_cv = (dir / "from-opencv.yaml").string();
  r = RunHolocap("-q calibrate import --format kalibr --in " + camchain + " --out " + from_kalibr);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_OK_AND_ASSIGN(const calib::Rig k2, calib::LoadRig(from_kalibr));
  ASSERT_EQ(k2.sensors.size(), rig.sensors.size());
  for (size_t i = 0; i < rig.sensors.size(); ++i) {
    EXPECT_EQ(k2.sensors[i].color.fx, kalibr.sensors[i].color.fx) << i;
    EXPECT_LT((k2.sensors[i].world_T_depth.matrix() - kalibr.sensors[i].world_T_depth.matrix()).cwiseAbs().maxCoeff(),
              1e-12)
        << i;
  }
  r = RunHolocap("-q calibrate import --format opencv --sensor bar3 --in " + cam + " --out " + from_cv);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_OK_AND_ASSIGN(const calib::Rig cv2, calib::LoadRig(from_cv));
  ASSERT_EQ(cv2.sensors.size(), 1u);
  EXPECT_EQ(cv2.sensors[0].id, "bar3");
  EXPECT_EQ(cv2.sensors[0].depth.fx, rig.sensors[3].depth.fx);
  EXPECT_LT((cv2.sensors[0].world_T_depth.matrix() - rig.sensors[3].world_T_depth.matrix()).cwiseAbs().maxCoeff(), 1e-9);
  r = RunHolocap("-q calibrate import --format kalibr --in " + cam + " --out " + from_kalibr);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("--in"));
  EXPECT_THAT(r.err, HasSubstr("Kalibr camchain"));
}

constexpr double kPi = 3.14159265358979323846;
constexpr const char* kBoard = "charuco:5x7:0.15:0.11:DICT_4X4_50";

// The board texture's layout is OpenCV's board frame: detecting the board in it puts corner id i
// at ObjectPoints()[i] scaled to pixels.
TEST(BoardSubjectTest, TextureMatchesTheBoardFrame) {
  ASSERT_OK_AND_ASSIGN(const calib::BoardSpec board, calib::ParseBoardSpec(kBoard));
  ASSERT_OK_AND_ASSIGN(auto subject, capture::BoardSubject::Create(board, {Transform::Identity()}, 30));
  const ColorImage& tex = subject->texture();
  Image<uint8_t> gray(tex.width(), tex.height());
  for (int y = 0; y < tex.height(); ++y)
    for (int x = 0; x < tex.width(); ++x) gray.at(x, y) = tex.at(x, y).r;
  ASSERT_OK_AND_ASSIGN(const calib::BoardDetection d, calib::DetectBoard(board, gray));
  ASSERT_TRUE(d.found) << d.reason;
  EXPECT_EQ(d.ids.size(), 24u);
  const double px_per_m = tex.width() / (board.cols * board.square_m);
  const std::vector<Eigen::Vector3d> object = board.ObjectPoints();
  for (size_t k = 0; k < d.ids.size(); ++k) {
    const Eigen::Vector2d expected = object[d.ids[k]].head<2>() * px_per_m - Eigen::Vector2d(0.5, 0.5);
    // Exact on the sharp texture (OpenCV's own ChArUco refinement alone is 0.49 px off here).
    EXPECT_LT((d.corners_px[k] - expected).norm(), 0.05) << d.ids[k];
  }
}

// The rig of a simulated ChArUco take: studio8 (1280x720 colour) when `full`, else studio8-small.
calib::Rig TakeRig(bool full) {
  Result<calib::Rig> rig = calib::LoadRig(
      (testing::SourceDir() / (full ? "configs/rig/studio8.yaml" : "configs/rig/studio8-small.yaml")).string());
  EXPECT_TRUE(rig.ok()) << rig.status().ToString();
  return rig.ok() ? *rig : calib::Rig{};
}

// Renders `frames` of the board moving through `rig`'s stage (CalibrationBoardPoses) to `seq`.
Status SimulateBoardTake(const calib::Rig& rig, const calib::BoardSpec& board, int frames, const std::string& seq) {
  HOLOCAP_ASSIGN_OR_RETURN(auto subject,
                           capture::BoardSubject::Create(board, capture::CalibrationBoardPoses(rig, board, frames), 30));
  capture::StudioSimulatorOptions options;
  options.threads = 2;
  HOLOCAP_ASSIGN_OR_RETURN(auto sim, capture::StudioSimulator::Create(rig, std::move(subject), options));
  return capture::SimulateSequence(sim.get(), seq, {.frames = frames, .name = "charuco-take"});
}

TEST(CalibrateCommandTest, RigRecoversSimulatedBarsAndDepthScale) {
  // By default issue #10's accuracy take: studio8 (1280x720 colour), 48 frames (about 100 s in a
  // release build; labelled heavy, so the sanitizer build leaves it out). HOLOCAP_CALIB_RIG_TAKE=quick
  // renders a quick one instead: studio8-small (640x360), 24 frames (about 10 s).
  const char* take_env = std::getenv("HOLOCAP_CALIB_RIG_TAKE");
  const bool full = take_env == nullptr || std::string(take_env) != "quick";
  const calib::Rig truth = TakeRig(full);
  ASSERT_OK_AND_ASSIGN(const calib::BoardSpec board, calib::ParseBoardSpec(kBoard));
  const int frames = full ? 48 : 24;
  testing::ScratchDir dir("holocap-calibrate-rig");
  const std::string seq = (dir / "seq").string();
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_OK(SimulateBoardTake(truth, board, frames, seq));
  const auto t1 = std::chrono::steady_clock::now();
  // What calibration starts from: every pose but bar0's off by centimetres and degrees, and bar3's
  // depth reading 1 % long (its unit says 1.01 mm per count; the counts are 1 mm).
  ASSERT_OK_AND_ASSIGN(calib::Rig start, calib::LoadRig(seq + "/rig.yaml"));
  for (size_t s = 1; s < start.sensors.size(); ++s)
    start.sensors[s].world_T_depth =
        start.sensors[s].world_T_depth * MakeTransform(Eigen::Vector3d(0.03, -0.02, 0.01), Eigen::Vector3d(0.05, 0.03, -0.04));
  start.sensors[3].depth_unit_m = 0.00101;
  ASSERT_OK(calib::SaveRig(start, seq + "/rig.yaml"));

  const std::string out = (dir / "rig.yaml").string();
  const CommandRun r = RunHolocap("-q calibrate rig --sequence " + seq + " --board " + kBoard + " --out " + out +
                                  " --depth-scale --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::printf("[ figures  ] simulate %.1f s, calibrate rig %.1f s\n", std::chrono::duration<double>(t1 - t0).count(),
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count());
  const json j = json::parse(r.out);
  EXPECT_EQ(j["format"], "holocap-calibrate-rig");
  EXPECT_EQ(j["anchor"], "bar0");
  ASSERT_OK_AND_ASSIGN(const calib::Rig got, calib::LoadRig(out));
  ASSERT_EQ(got.sensors.size(), truth.sensors.size());
  double worst_mm = 0, worst_deg = 0, worst_unit = 0, injected_unit = 0;
  for (size_t s = 0; s < truth.sensors.size(); ++s) {
    const Transform& a = got.sensors[s].world_T_depth;
    const Transform& b = truth.sensors[s].world_T_depth;
    const double mm = 1e3 * (a.translation() - b.translation()).norm();
    const double deg = Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() * 180 / kPi;
    const double unit = std::abs(got.sensors[s].depth_unit_m - 0.001) / 0.001;
    std::printf("[ figures  ] %s: %d views, rms %.3f px, position error %.3f mm, orientation error %.4f deg, depth "
                "scale %.5f, unit error %.4f %%\n",
                truth.sensors[s].id.c_str(), j["sensors"][s]["views"].get<int>(), j["sensors"][s]["rms_px"].get<double>(),
                mm, deg, j["sensors"][s].value("depth_scale", 0.0), 100 * unit);
    worst_mm = std::max(worst_mm, mm);
    worst_deg = std::max(worst_deg, deg);
    if (s == 3) injected_unit = unit;
    else worst_unit = std::max(worst_unit, unit);
  }
  std::printf("[ figures  ] rig: rms %.3f px, %d views in %d of %d frames; worst %.3f mm, %.4f deg, depth unit "
              "%.4f %% (bar3, 1 %% injected: %.4f %%)\n",
              j["rms_px"].get<double>(), j["views_used"].get<int>(), j["frames_used"].get<int>(), frames, worst_mm,
              worst_deg, 100 * worst_unit, 100 * injected_unit);
  // Issue #10's targets are 1 mm and 0.05°, on the full take (studio8, 48 frames): 0.633 mm and
  // 0.0207° measured (rms 0.172 px) since the simulator filters textures over each pixel's
  // footprint (1.10 mm / 0.031° with the aliased corners before). The quick take (half-size
  // images, 8-11 views per bar) measured 6.5 mm and 0.19°. The adjustment itself meets the targets
  // on synthetic corners with 0.15 px noise (rig_calibration_test.cc).
  EXPECT_LT(worst_mm, full ? 1.0 : 10.0);
  EXPECT_LT(worst_deg, full ? 0.05 : 0.25);
  // bar3's 1 % depth scale error comes back to within 0.1 % (#10's target); the other bars' units
  // move by less than 0.1 % (full) or 0.3 % (quick: fewer, coarser depth pixels on the board).
  EXPECT_LT(injected_unit, 0.001);
  EXPECT_LT(worst_unit, full ? 0.001 : 0.003);
}

// --depth-to-color: every bar's color_T_depth fitted to the board plane in its depth images, from
// a start 27 mm and 0.6 degrees off on every bar but the anchor (whose colour pose defines the
// world; bar3's depth also 1 % long). Quick take by default, HOLOCAP_CALIB_RIG_TAKE=full for the
// studio8 one.
TEST(CalibrateCommandTest, RigFitsDepthToColourFromTheBoardPlane) {
  const char* take_env = std::getenv("HOLOCAP_CALIB_RIG_TAKE");
  const bool full = take_env != nullptr && std::string(take_env) == "full";
  const calib::Rig truth = TakeRig(full);
  ASSERT_OK_AND_ASSIGN(const calib::BoardSpec board, calib::ParseBoardSpec(kBoard));
  testing::ScratchDir dir("holocap-calibrate-d2c");
  const std::string seq = (dir / "seq").string();
  ASSERT_OK(SimulateBoardTake(truth, board, full ? 48 : 24, seq));
  ASSERT_OK_AND_ASSIGN(calib::Rig start, calib::LoadRig(seq + "/rig.yaml"));
  for (size_t s = 1; s < start.sensors.size(); ++s) {
    const Transform world_T_color = start.sensors[s].world_T_color();
    start.sensors[s].color_T_depth =
        start.sensors[s].color_T_depth * MakeTransform(Eigen::Vector3d(0.006, -0.008, 0.003), Eigen::Vector3d(0.02, -0.015, 0.01));
    start.sensors[s].world_T_depth = world_T_color * start.sensors[s].color_T_depth;
  }
  start.sensors[3].depth_unit_m = 0.00101;
  ASSERT_OK(calib::SaveRig(start, seq + "/rig.yaml"));
  const std::string out = (dir / "rig.yaml").string();
  const CommandRun r = RunHolocap("-q calibrate rig --sequence " + seq + " --board " + kBoard + " --out " + out +
                                  " --depth-to-color --depth-scale --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  ASSERT_OK_AND_ASSIGN(const calib::Rig got, calib::LoadRig(out));
  double worst_mm = 0, worst_deg = 0, start_mm = 0;
  for (size_t s = 0; s < truth.sensors.size(); ++s) {
    const Transform& a = got.sensors[s].color_T_depth;
    const Transform& b = truth.sensors[s].color_T_depth;
    const double mm = 1e3 * (a.translation() - b.translation()).norm();
    const double deg = Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() * 180 / kPi;
    start_mm = std::max(start_mm, 1e3 * (start.sensors[s].color_T_depth.translation() - b.translation()).norm());
    const json& d = j["sensors"][s]["depth_to_color"];
    std::printf("[ figures  ] %s: color_T_depth error %.2f mm, %.3f deg (%d planes, %d pixels, rms %.1f mm, depth scale "
                "%.4f, normal spread %.3f)\n",
                truth.sensors[s].id.c_str(), mm, deg, d["planes"].get<int>(), d["points"].get<int>(),
                1e3 * d["rms_m"].get<double>(), d["depth_scale"].get<double>(), d["normal_spread"].get<double>());
    worst_mm = std::max(worst_mm, mm);
    worst_deg = std::max(worst_deg, deg);
  }
  std::printf("[ figures  ] depth-to-colour: worst %.2f mm, %.3f deg (start %.1f mm off)\n", worst_mm, worst_deg, start_mm);
  // Measured (2026-12-14): quick take (320x288 depth, 6-11 board planes per bar) 1.5-10.9 mm and
  // at most 0.27 deg; full take (640x576, 18-24 planes) 1.3-3.3 mm and at most 0.031 deg. What is
  // left is mostly the depth scale, fitted with it (0.07-0.14 % high on every bar of the full take),
  // trading against the translation along the view: the board's distances vary by only ±16 %.
  EXPECT_GT(start_mm, 25.0);
  EXPECT_LT(worst_mm, full ? 5.0 : 15.0);
  EXPECT_LT(worst_deg, full ? 0.05 : 0.4);
}

// ChArUco corners detected in rendered views agree with the ground-truth projections: no bias
// (a half-pixel convention error would show as a mean of ±0.5 px) and a small spread.
// `holocap simulate --subject board:SPEC` writes a calibration take that `calibrate rig` solves
// (rig.yaml's poses are the truth there; calibrate rig re-estimates all but the anchor's), and a
// board spec it cannot draw is refused naming it.
TEST(BoardSubjectTest, SimulateWritesABoardTakeThatCalibrates) {
  testing::ScratchDir dir("holocap-board-take");
  const std::string seq = (dir / "seq").string();
  const CommandRun sim = RunHolocap("-q simulate --rig configs/rig/studio8-small.yaml --subject board:" +
                                    std::string(kBoard) + " --frames 16 --out " + seq);
  ASSERT_EQ(sim.exit_code, 0) << sim.err;
  ASSERT_OK_AND_ASSIGN(const calib::Rig truth, calib::LoadRig(seq + "/rig.yaml"));
  const std::string out = (dir / "rig.yaml").string();
  const CommandRun r = RunHolocap("-q calibrate rig --sequence " + seq + " --board " + kBoard + " --out " + out +
                                  " --min-views 2 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(r.out)["frames_used"], 16);
  ASSERT_OK_AND_ASSIGN(const calib::Rig got, calib::LoadRig(out));
  double worst_mm = 0;
  for (size_t s = 0; s < truth.sensors.size(); ++s)
    worst_mm = std::max(worst_mm, 1e3 * (got.sensors[s].world_T_depth.translation() -
                                         truth.sensors[s].world_T_depth.translation()).norm());
  std::printf("[ figures  ] simulate --subject board: 16 frames, calibrate rig worst bar %.2f mm\n", worst_mm);
  EXPECT_LT(worst_mm, 15.0);

  const CommandRun chess = RunHolocap("-q simulate --rig configs/rig/studio8-small.yaml --subject "
                                      "board:chessboard:9x6:0.025 --frames 2 --out " + (dir / "chess").string());
  EXPECT_NE(chess.exit_code, 0);
  EXPECT_THAT(chess.err, HasSubstr("--subject board:chessboard:9x6:0.025"));
  EXPECT_THAT(chess.err, HasSubstr("not a ChArUco board"));
}

TEST(BoardSubjectTest, RenderedCornersAreUnbiased) {
  ASSERT_OK_AND_ASSIGN(const calib::Rig truth, calib::LoadRig((testing::SourceDir() / "configs/rig/studio8.yaml").string()));
  ASSERT_OK_AND_ASSIGN(const calib::BoardSpec board, calib::ParseBoardSpec(kBoard));
  const std::vector<Transform> poses = capture::CalibrationBoardPoses(truth, board, 8);
  ASSERT_OK_AND_ASSIGN(auto subject, capture::BoardSubject::Create(board, poses, 30));
  capture::StudioSimulatorOptions options;
  options.threads = 2;
  ASSERT_OK_AND_ASSIGN(auto sim, capture::StudioSimulator::Create(truth, std::move(subject), options));
  const std::vector<Eigen::Vector3d> object = board.ObjectPoints();
  Eigen::Vector2d bias = Eigen::Vector2d::Zero();
  int corners = 0;
  std::vector<double> view_rms;
  for (int f = 0; f < 8; ++f) {
    ASSERT_OK_AND_ASSIGN(const capture::SimulatedFrame frame, sim->Render(f));
    for (const capture::Frame& fm : frame.frame_set.frames) {
      Image<uint8_t> gray(fm.color.width(), fm.color.height());
      for (size_t i = 0; i < gray.size(); ++i) gray.data()[i] = fm.color.data()[i].g;
      ASSERT_OK_AND_ASSIGN(const calib::BoardDetection d, calib::DetectBoard(board, gray));
      if (!d.found) continue;
      const calib::Sensor& s = truth.sensors[fm.sensor_index];
      const Transform color_T_board = s.world_T_color().inverse() * poses[f];
      double sq = 0;
      for (size_t k = 0; k < d.ids.size(); ++k) {
        const Eigen::Vector2d e = d.corners_px[k] - s.color.Project(color_T_board * object[d.ids[k]]);
        bias += e;
        sq += e.squaredNorm();
        ++corners;
      }
      view_rms.push_back(std::sqrt(sq / d.ids.size()));
    }
  }
  ASSERT_GE(view_rms.size(), 16u);
  bias /= corners;
  std::sort(view_rms.begin(), view_rms.end());
  const double median = view_rms[view_rms.size() / 2];
  std::printf("[ figures  ] rendered ChArUco corners: %zu views, %d corners, bias (%.3f, %.3f) px, median view rms %.3f "
              "px, worst %.3f px\n",
              view_rms.size(), corners, bias.x(), bias.y(), median, view_rms.back());
  EXPECT_LT(bias.norm(), 0.05);
  // 0.083 px measured (0.301 px when the simulator sampled textures at pixel centres only, aliased).
  EXPECT_LT(median, 0.15);
}

}  // namespace
}  // namespace holocap
