#include "calib/rig_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <cstring>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <random>

#include "support/test_env.h"

namespace holocap::calib {
namespace {

using ::testing::HasSubstr;

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof(double)) == 0; }

Rig RandomRig(std::mt19937* prng) {
  std::uniform_real_distribution<double> u(-1, 1);
  Rig rig;
  for (int i = 0; i < 3; ++i) {
    Sensor s;
    s.id = "bar" + std::to_string(i);
    s.serial = i == 1 ? "odd \"serial\" \\ x" : "SIM-000" + std::to_string(i);
    s.depth = CameraModel::Pinhole(640, 576, 504 + u(*prng), 504 + u(*prng) / 3, 320 + u(*prng), 288 + u(*prng));
    s.color = CameraModel::Pinhole(1280, 720, 900 + u(*prng), 900.1 / 7, 640 + u(*prng), 360 + u(*prng),
                                   Distortion::BrownConrady(u(*prng) / 10, u(*prng) / 100, u(*prng) / 1000,
                                                            u(*prng) * 1e-5, u(*prng) * 1e-20));
    s.depth_unit_m = i == 2 ? 1.0 / 5000.0 : 0.001;
    s.min_depth_m = 0.25 + u(*prng) / 10;
    s.max_depth_m = 5.0 + u(*prng);
    s.color_T_depth = MakeTransform({u(*prng) / 50, u(*prng) / 50, u(*prng) / 50}, {0.032 + u(*prng) / 1000, 0, 0});
    s.world_T_depth = MakeTransform({u(*prng) * 3, u(*prng), u(*prng)}, {u(*prng) * 2, 0.9 + u(*prng), u(*prng) * 2});
    s.time_offset_ns = i == 0 ? -1234567890123 : i;
    rig.sensors.push_back(s);
  }
  return rig;
}

void ExpectCameraBitsEqual(const CameraModel& a, const CameraModel& b) {
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  EXPECT_TRUE(SameBits(a.fx, b.fx) && SameBits(a.fy, b.fy) && SameBits(a.cx, b.cx) && SameBits(a.cy, b.cy));
  EXPECT_EQ(a.distortion.model, b.distortion.model);
  for (int k = 0; k < 5; ++k) EXPECT_TRUE(SameBits(a.distortion.k[k], b.distortion.k[k])) << k;
}

TEST(RigIoTest, SaveThenLoadGivesTheSameDoublesBitForBit) {
  std::mt19937 prng(11);
  const Rig rig = RandomRig(&prng);
  ASSERT_OK(rig.Validate());
  testing::ScratchDir dir;
  const std::string path = (dir / "rig.yaml").string();
  ASSERT_OK(SaveRig(rig, path));
  ASSERT_OK_AND_ASSIGN(Rig loaded, LoadRig(path));
  ASSERT_EQ(loaded.sensors.size(), rig.sensors.size());
  for (size_t i = 0; i < rig.sensors.size(); ++i) {
    const Sensor& a = rig.sensors[i];
    const Sensor& b = loaded.sensors[i];
    EXPECT_EQ(a.id, b.id);
    EXPECT_EQ(a.serial, b.serial);
    ExpectCameraBitsEqual(a.depth, b.depth);
    ExpectCameraBitsEqual(a.color, b.color);
    EXPECT_TRUE(SameBits(a.depth_unit_m, b.depth_unit_m));
    EXPECT_TRUE(SameBits(a.min_depth_m, b.min_depth_m) && SameBits(a.max_depth_m, b.max_depth_m));
    EXPECT_EQ(a.time_offset_ns, b.time_offset_ns);
    const auto ca = TransformToRowMajor(a.color_T_depth), cb = TransformToRowMajor(b.color_T_depth);
    const auto wa = TransformToRowMajor(a.world_T_depth), wb = TransformToRowMajor(b.world_T_depth);
    for (int k = 0; k < 16; ++k) {
      EXPECT_TRUE(SameBits(ca[k], cb[k])) << "color_T_depth[" << k << "]";
      EXPECT_TRUE(SameBits(wa[k], wb[k])) << "world_T_depth[" << k << "]";
    }
  }
  // Saving what was loaded gives the same text: nothing drifts over repeated round trips.
  EXPECT_EQ(RigToYaml(loaded), testing::ReadFile(path));
  // No temporary file is left beside the target.
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

constexpr const char* kRigHead = R"(sensors:
  - id: bar0
    serial: SIM-0000
    depth:
      size: [640, 576]
)";
constexpr const char* kRigTail = R"(      distortion: {model: none}
      range_m: [0.25, 5.0]
    color:
      size: [1280, 720]
      K: [900.0, 900.0, 640.0, 360.0]
      distortion: {model: brown_conrady, k: [0.1, -0.2, 0.001, 0.002, 0.0]}
    color_T_depth: [1,0,0,0.032, 0,1,0,0, 0,0,1,0, 0,0,0,1]
    world_T_depth: [1,0,0,0, 0,1,0,1.5, 0,0,1,-2, 0,0,0,1]
    time_offset_ns: 0
)";

std::string RigText(const std::string& middle) { return std::string(kRigHead) + middle + kRigTail; }

TEST(RigIoTest, ValidTextLoads) {
  testing::ScratchDir dir;
  testing::WriteFile(dir / "rig.yaml", RigText("      K: [504.0, 504.0, 320.0, 288.0]\n      unit_m: 0.001\n"));
  ASSERT_OK_AND_ASSIGN(Rig rig, LoadRig((dir / "rig.yaml").string()));
  ASSERT_EQ(rig.sensors.size(), 1u);
  EXPECT_EQ(rig.sensors[0].depth.fx, 504.0);
  EXPECT_EQ(rig.sensors[0].color.distortion.model, Distortion::Model::kBrownConrady);
  EXPECT_EQ(rig.sensors[0].color.distortion.k[1], -0.2);
  EXPECT_EQ(rig.sensors[0].world_T_depth.translation().y(), 1.5);
}

TEST(RigIoTest, MissingKeyNamesFileLineAndKey) {
  testing::ScratchDir dir;
  const std::string path = (dir / "rig.yaml").string();
  testing::WriteFile(path, RigText("      unit_m: 0.001\n"));  // no K
  const Result<Rig> r = LoadRig(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  // The depth map starts on line 5 (its first key, size).
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":5:"));
  EXPECT_THAT(r.status().message(), HasSubstr("missing key 'sensors[0].depth.K'"));
}

TEST(RigIoTest, WrongTypeNamesFileLineAndKey) {
  testing::ScratchDir dir;
  const std::string path = (dir / "rig.yaml").string();
  testing::WriteFile(path, RigText("      K: [504.0, 504.0, 320.0, 288.0]\n      unit_m: millimetre\n"));
  const Result<Rig> r = LoadRig(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":7:"));
  EXPECT_THAT(r.status().message(), HasSubstr("key 'sensors[0].depth.unit_m': expected a number, got 'millimetre'"));
}

TEST(RigIoTest, WrongCountUnknownKeyAndNonRigidTransformAreRejected) {
  testing::ScratchDir dir;
  const std::string path = (dir / "rig.yaml").string();
  testing::WriteFile(path, RigText("      K: [504.0, 504.0, 320.0]\n      unit_m: 0.001\n"));
  Result<Rig> r = LoadRig(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("sensors[0].depth.K': expected 4 numbers [fx, fy, cx, cy], got 3"));

  testing::WriteFile(path, RigText("      K: [504.0, 504.0, 320.0, 288.0]\n      unit_mm: 0.001\n"));
  r = LoadRig(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("unknown key 'sensors[0].depth.unit_mm'"));
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":7:"));

  std::string text = RigText("      K: [504.0, 504.0, 320.0, 288.0]\n      unit_m: 0.001\n");
  text.replace(text.find("world_T_depth: [1,0,0,0"), 23, "world_T_depth: [2,0,0,0");
  testing::WriteFile(path, text);
  r = LoadRig(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr("key 'sensors[0].world_T_depth': is not a rigid transform"));

  testing::WriteFile(path, "sensors:\n  - id: Bar0\n");
  r = LoadRig(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("'Bar0' must match [a-z0-9_-]+"));
}

TEST(RigIoTest, ImportsOpenCvFileStorageAndAgreesWithProjectPoints) {
  testing::ScratchDir dir;
  const std::string path = (dir / "camera.yml").string();
  const cv::Matx33d k(612.5, 0, 318.25, 0, 611.75, 241.5, 0, 0, 1);
  const cv::Matx<double, 1, 5> dist(0.11, -0.27, 0.0012, -0.0007, 0.09);
  const cv::Vec3d rvec(0.2, -0.4, 0.1);
  const cv::Vec3d tvec(0.05, -0.1, 1.2);
  cv::Matx33d r;
  cv::Rodrigues(rvec, r);
  {
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    fs << "image_width" << 640 << "image_height" << 480;
    fs << "camera_matrix" << cv::Mat(k) << "distortion_coefficients" << cv::Mat(dist);
    fs << "R" << cv::Mat(r) << "T" << cv::Mat(tvec);
  }
  ASSERT_THAT(testing::ReadFile(path), HasSubstr("!!opencv-matrix"));
  ASSERT_OK_AND_ASSIGN(Rig rig, ImportOpenCvCalibration(path, {.sensor_id = "cam0"}));
  ASSERT_EQ(rig.sensors.size(), 1u);
  const Sensor& s = rig.sensors[0];
  EXPECT_EQ(s.depth.width, 640);
  EXPECT_EQ(s.depth.height, 480);
  EXPECT_DOUBLE_EQ(s.depth.fx, 612.5);
  EXPECT_DOUBLE_EQ(s.depth.fy, 611.75);
  EXPECT_DOUBLE_EQ(s.depth.cx, 318.25);
  EXPECT_DOUBLE_EQ(s.depth.cy, 241.5);
  ASSERT_EQ(s.depth.distortion.model, Distortion::Model::kBrownConrady);
  for (int i = 0; i < 5; ++i) EXPECT_DOUBLE_EQ(s.depth.distortion.k[i], dist(i));
  // Independent reference: cv::projectPoints with the same K, distortion, R, T.
  std::vector<cv::Point3d> world = {{0.1, 0.2, 0.3}, {-0.2, 0.1, 0.5}, {0.0, -0.15, 0.1}};
  std::vector<cv::Point2d> expected;
  cv::projectPoints(world, rvec, tvec, k, dist, expected);
  const Transform camera_T_world = s.world_T_depth.inverse();
  for (size_t i = 0; i < world.size(); ++i) {
    const Eigen::Vector2d uv = s.depth.Project(camera_T_world * Eigen::Vector3d(world[i].x, world[i].y, world[i].z));
    EXPECT_NEAR(uv.x(), expected[i].x, 1e-6);
    EXPECT_NEAR(uv.y(), expected[i].y, 1e-6);
  }
}

TEST(RigIoTest, OpenCvMissingCameraMatrixNamesTheKey) {
  testing::ScratchDir dir;
  const std::string path = (dir / "camera.yml").string();
  {
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    fs << "image_width" << 640 << "image_height" << 480;
  }
  const Result<Rig> r = ImportOpenCvCalibration(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr(path));
  EXPECT_THAT(r.status().message(), HasSubstr("missing key 'camera_matrix'"));
}

Eigen::Matrix4d RandomRigid(std::mt19937* prng) {
  std::uniform_real_distribution<double> u(-1, 1);
  return MakeTransform({u(*prng), u(*prng), u(*prng)}, {u(*prng) * 0.3, u(*prng) * 0.3, u(*prng) * 0.3}).matrix();
}

std::string KalibrRows(const Eigen::Matrix4d& m) {
  // PyYAML's style: the list rows at the same indent as the key.
  std::string out = "  T_cn_cnm1:\n";
  for (int r = 0; r < 4; ++r)
    out += fmt::format("  - [{:.17g}, {:.17g}, {:.17g}, {:.17g}]\n", m(r, 0), m(r, 1), m(r, 2), m(r, 3));
  return out;
}

TEST(RigIoTest, ImportsKalibrCamchainComposingTheChain) {
  std::mt19937 prng(5);
  const Eigen::Matrix4d t1 = RandomRigid(&prng);  // cam1 from cam0
  const Eigen::Matrix4d t2 = RandomRigid(&prng);  // cam2 from cam1
  std::string text;
  for (int i = 0; i < 3; ++i) {
    text += fmt::format("cam{}:\n", i);
    text += "  camera_model: pinhole\n";
    text += fmt::format("  distortion_coeffs: [{}, -0.05, 0.001, -0.002]\n", 0.1 * (i + 1));
    text += "  distortion_model: radtan\n";
    text += fmt::format("  intrinsics: [{}, 461.2, 362.5, 248.1]\n", 458.5 + i);
    text += "  resolution: [752, 480]\n";
    text += fmt::format("  rostopic: /cam{}/image_raw\n", i);
    if (i == 1) text += KalibrRows(t1);
    if (i == 2) text += KalibrRows(t2);
    if (i > 0) text += "  cam_overlaps: [0]\n";
  }
  testing::ScratchDir dir;
  const std::string path = (dir / "camchain.yaml").string();
  testing::WriteFile(path, text);
  ASSERT_OK_AND_ASSIGN(Rig rig, ImportKalibrCamchain(path));
  ASSERT_EQ(rig.sensors.size(), 3u);
  EXPECT_EQ(rig.sensors[2].id, "cam2");
  EXPECT_EQ(rig.sensors[1].depth.width, 752);
  EXPECT_EQ(rig.sensors[1].depth.fx, 459.5);
  EXPECT_EQ(rig.sensors[1].depth.cy, 248.1);
  EXPECT_EQ(rig.sensors[2].depth.distortion.model, Distortion::Model::kBrownConrady);
  EXPECT_NEAR(rig.sensors[2].depth.distortion.k[0], 0.3, 1e-15);
  EXPECT_EQ(rig.sensors[2].depth.distortion.k[3], -0.002);
  EXPECT_EQ(rig.sensors[2].depth.distortion.k[4], 0.0);
  // Manual products: cam0 is the world; cam2_T_cam0 = t2 * t1.
  const Eigen::Matrix4d world_T_cam1 = t1.inverse();
  const Eigen::Matrix4d world_T_cam2 = (t2 * t1).inverse();
  EXPECT_TRUE(rig.sensors[0].world_T_depth.matrix().isIdentity(0));
  EXPECT_LT((rig.sensors[1].world_T_depth.matrix() - world_T_cam1).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((rig.sensors[2].world_T_depth.matrix() - world_T_cam2).cwiseAbs().maxCoeff(), 1e-12);
  // And the composition is not the same as using t2 alone (the chain matters).
  EXPECT_GT((rig.sensors[2].world_T_depth.matrix() - t2.inverse()).cwiseAbs().maxCoeff(), 1e-3);
}

TEST(RigIoTest, KalibrEquidistantModelIsRejectedNamingTheKey) {
  testing::ScratchDir dir;
  const std::string path = (dir / "camchain.yaml").string();
  testing::WriteFile(path, "cam0:\n  camera_model: pinhole\n  distortion_coeffs: [0, 0, 0, 0]\n"
                           "  distortion_model: equidistant\n  intrinsics: [458, 457, 367, 248]\n"
                           "  resolution: [752, 480]\n");
  const Result<Rig> r = ImportKalibrCamchain(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":4:"));
  EXPECT_THAT(r.status().message(), HasSubstr("cam0.distortion_model"));
  EXPECT_THAT(r.status().message(), HasSubstr("equidistant"));
}

}  // namespace
}  // namespace holocap::calib
