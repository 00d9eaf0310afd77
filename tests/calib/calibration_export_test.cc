// Kalibr camchain and OpenCV YAML export: written, read back through ImportKalibrCamchain /
// ImportOpenCvCalibration (and cv::FileStorage), the cameras and relative poses come back exact.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "calib/calibration_export.h"
#include "calib/rig_io.h"
#include "support/test_env.h"

namespace holocap::calib {
namespace {

using ::testing::HasSubstr;

Rig ThreeBars() {
  Rig rig;
  for (int i = 0; i < 3; ++i) {
    Sensor s;
    s.id = fmt::format("bar{}", i);
    s.serial = fmt::format("SIM-{:04d}", i);
    s.color = CameraModel::Pinhole(1280, 720, 605.25 + i, 604.5 + i, 640.125, 360.5 - i,
                                   Distortion::BrownConrady(0.1 * i, -0.05, 0.001, -0.0005, 0));
    s.depth = CameraModel::Pinhole(640, 576, 504, 504, 320, 288);
    s.color_T_depth = MakeTransform(Eigen::Vector3d(0.004, -0.003, 0.002), Eigen::Vector3d(-0.032, -0.002, 0.004));
    s.world_T_depth = MakeTransform(Eigen::Vector3d(0.1 * i, 0.7 * i, -0.2), Eigen::Vector3d(1.5 * i, 0.9 + 0.1 * i, 2.0));
    rig.sensors.push_back(s);
  }
  return rig;
}

TEST(CalibrationExportTest, KalibrCamchainRoundTrips) {
  const Rig rig = ThreeBars();
  ASSERT_OK_AND_ASSIGN(const std::string text, RigToKalibrCamchain(rig, ExportCamera::kColor));
  testing::ScratchDir dir("holocap-calib-export");
  testing::WriteFile(dir / "camchain.yaml", text);
  ASSERT_OK_AND_ASSIGN(const Rig back, ImportKalibrCamchain((dir / "camchain.yaml").string()));
  ASSERT_EQ(back.sensors.size(), 3u);
  const Transform color0_T_world = rig.sensors[0].world_T_color().inverse();
  for (size_t i = 0; i < 3; ++i) {
    const CameraModel& a = rig.sensors[i].color;
    const CameraModel& b = back.sensors[i].color;
    EXPECT_EQ(b.width, a.width);
    EXPECT_EQ(b.fx, a.fx);
    EXPECT_EQ(b.cy, a.cy);
    for (int k = 0; k < 4; ++k) EXPECT_EQ(b.distortion.k[k], a.distortion.k[k]) << i << " " << k;
    // Kalibr's cam0 is the world.
    const Transform expected = color0_T_world * rig.sensors[i].world_T_color();
    EXPECT_LT((back.sensors[i].world_T_depth.matrix() - expected.matrix()).cwiseAbs().maxCoeff(), 1e-12) << i;
  }
  // The text is the documented Kalibr layout.
  EXPECT_THAT(text, HasSubstr("cam0:\n  camera_model: pinhole\n  intrinsics: [605.25, 604.5, 640.125, 360.5]\n"
                              "  distortion_model: radtan"));
  EXPECT_THAT(text, HasSubstr("rostopic: /bar2/color"));
}

TEST(CalibrationExportTest, KalibrRefusesK3) {
  Rig rig = ThreeBars();
  rig.sensors[1].color.distortion.k[4] = 0.02;
  const Result<std::string> r = RigToKalibrCamchain(rig, ExportCamera::kColor);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("sensor 'bar1'"));
  EXPECT_THAT(r.status().message(), HasSubstr("--fix-k3"));
}

TEST(CalibrationExportTest, OpenCvYamlRoundTrips) {
  const Rig rig = ThreeBars();
  ASSERT_OK_AND_ASSIGN(const std::string text, SensorToOpenCvYaml(rig, "bar2", ExportCamera::kColor));
  testing::ScratchDir dir("holocap-calib-export");
  const std::string path = (dir / "bar2.yaml").string();
  testing::WriteFile(path, text);
  ASSERT_OK_AND_ASSIGN(const Rig back, ImportOpenCvCalibration(path, {.sensor_id = "bar2"}));
  const CameraModel& a = rig.sensors[2].color;
  const CameraModel& b = back.sensors[0].color;
  EXPECT_EQ(b.fx, a.fx);
  EXPECT_EQ(b.cx, a.cx);
  for (int k = 0; k < 5; ++k) EXPECT_EQ(b.distortion.k[k], a.distortion.k[k]) << k;
  EXPECT_LT((back.sensors[0].world_T_depth.matrix() - rig.sensors[2].world_T_color().matrix()).cwiseAbs().maxCoeff(),
            1e-12);
  cv::FileStorage fs(path, cv::FileStorage::READ);
  ASSERT_TRUE(fs.isOpened());
  cv::Mat k;
  fs["camera_matrix"] >> k;
  ASSERT_EQ(k.rows, 3);
  EXPECT_EQ(k.at<double>(0, 0), a.fx);
  const Result<std::string> missing = SensorToOpenCvYaml(rig, "bar9", ExportCamera::kColor);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace holocap::calib
