// CalibrateRigExtrinsics on a synthetic 8-bar ring (colour cameras with lens distortion, a 9x6
// chessboard moved through the stage, corners with 0.15 px noise): bar poses within the issue #10
// targets (1 mm, 0.05°) of ground truth; a 1 % depth scale error recovered to 0.1 % from the board
// plane; missing views give errors naming the sensor.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "calib/rig_calibration.h"
#include "support/test_env.h"

namespace holocap::calib {
namespace {

using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

// OpenCV camera frame (x right, y down, z forward) at `eye` looking at `target`, world +Y up.
Transform LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitY()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Transform t = Transform::Identity();
  t.linear().col(0) = x;
  t.linear().col(1) = y;
  t.linear().col(2) = z;
  t.translation() = eye;
  return t;
}

Rig RingRig() {
  Rig rig;
  for (int i = 0; i < 8; ++i) {
    Sensor s;
    s.id = fmt::format("bar{}", i);
    s.serial = fmt::format("SIM-{:04d}", i);
    s.color = CameraModel::Pinhole(1280, 720, 610 + 3 * i, 609 + 3 * i, 640.5 - i, 360.2 + i,
                                   Distortion::BrownConrady(0.08, -0.05, 0.0004, -0.0003, 0.01));
    s.depth = CameraModel::Pinhole(320, 288, 252, 252, 160, 144);
    s.color_T_depth = MakeTransform(Eigen::Vector3d(0.004, -0.003, 0.002), Eigen::Vector3d(-0.032, -0.002, 0.004));
    const double a = 2 * kPi * i / 8 + 0.1;
    const double h = i % 2 ? 1.9 : 0.7;
    const Transform world_T_color =
        LookAt(Eigen::Vector3d(2.3 * std::cos(a), h, 2.3 * std::sin(a)), Eigen::Vector3d(0.05 * i, 1.2, 0));
    s.world_T_depth = world_T_color * s.color_T_depth;
    rig.sensors.push_back(s);
  }
  return rig;
}

struct Take {
  std::vector<Transform> world_T_board;
  std::vector<std::vector<BoardDetection>> detections;  // [frame][sensor]
};

// The board centred at random points of the stage, facing random directions (tilted ±25°).
Take SimulateTake(const Rig& rig, const BoardSpec& board, int frames, double noise_px, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> noise(0, noise_px);
  const std::vector<Eigen::Vector3d> object = board.ObjectPoints();
  const Eigen::Vector3d centre((board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0);
  Take take;
  for (int f = 0; f < frames; ++f) {
    const double yaw = kPi * u(rng), tilt = 25 * kPi / 180 * u(rng), roll = kPi * u(rng);
    const Eigen::Matrix3d r = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(tilt, Eigen::Vector3d::UnitX()) *
                               Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()))
                                  .toRotationMatrix();
    Transform wb = Transform::Identity();
    wb.linear() = r;
    wb.translation() = Eigen::Vector3d(0.6 * u(rng), 1.2 + 0.5 * u(rng), 0.6 * u(rng)) - r * centre;
    take.world_T_board.push_back(wb);
    std::vector<BoardDetection> row;
    for (const Sensor& s : rig.sensors) {
      BoardDetection d;
      d.image_width = s.color.width;
      d.image_height = s.color.height;
      const Transform cb = s.world_T_color().inverse() * wb;
      // Seen from the front (the camera on the board's −z side), within 70° of the normal.
      const Eigen::Vector3d to_camera = -(cb * centre).normalized();
      const bool facing = to_camera.dot(-cb.linear().col(2)) > std::cos(70 * kPi / 180);
      bool inside = facing;
      for (size_t k = 0; k < object.size() && inside; ++k) {
        const Eigen::Vector3d p = cb * object[k];
        const Eigen::Vector2d uv = s.color.Project(p);
        inside = p.z() > 0.3 && uv.x() > 5 && uv.y() > 5 && uv.x() < s.color.width - 6 && uv.y() < s.color.height - 6;
        d.ids.push_back(static_cast<int>(k));
        d.corners_px.push_back(uv + Eigen::Vector2d(noise(rng), noise(rng)));
      }
      d.found = inside;
      if (!inside) {
        d.ids.clear();
        d.corners_px.clear();
        d.reason = "not visible";
      }
      row.push_back(d);
    }
    take.detections.push_back(row);
  }
  return take;
}

// Depth of the board plane (plus one square of margin) in the depth camera, scaled by
// (1 + scale_error), with noise and 1 mm quantisation; 0 elsewhere.
Image<uint16_t> RenderBoardDepth(const BoardSpec& board, const CameraModel& cam, const Transform& depth_T_board,
                                 double scale_error, std::mt19937* rng) {
  std::normal_distribution<double> noise(0, 0.0015);
  Image<uint16_t> depth(cam.width, cam.height, 0);
  const Eigen::Vector3d n = depth_T_board.linear().col(2), o = depth_T_board.translation();
  const Transform board_T_depth = depth_T_board.inverse();
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const Eigen::Vector3d ray = cam.Unproject(Eigen::Vector2d(x, y), 1.0);
      const double z = n.dot(o) / n.dot(ray);
      if (!(z > 0)) continue;
      const Eigen::Vector3d pb = board_T_depth * (ray * z);
      if (pb.x() < -board.square_m || pb.y() < -board.square_m || pb.x() > board.cols * board.square_m ||
          pb.y() > board.rows * board.square_m)
        continue;
      depth.at(x, y) = static_cast<uint16_t>(std::lround((z * (1 + scale_error) + noise(*rng)) / 0.001));
    }
  return depth;
}

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle() * 180 / kPi;
}

TEST(RigCalibrationTest, RecoversEightBarPosesWithinTheTargets) {
  const Rig truth = RingRig();
  ASSERT_OK(truth.Validate());
  ASSERT_OK_AND_ASSIGN(const BoardSpec board, ParseBoardSpec("chessboard:9x6:0.06"));
  const Take take = SimulateTake(truth, board, 80, 0.15, 7);
  Rig start = truth;
  for (size_t s = 1; s < start.sensors.size(); ++s) start.sensors[s].world_T_depth = Transform::Identity();  // ignored
  ASSERT_OK_AND_ASSIGN(const RigCalibration c, CalibrateRigExtrinsics(board, start, take.detections, {.anchor_sensor = 0}));
  double worst_mm = 0, worst_deg = 0;
  for (size_t s = 0; s < truth.sensors.size(); ++s) {
    const Transform& est = c.rig.sensors[s].world_T_depth;
    const Transform& gt = truth.sensors[s].world_T_depth;
    const double mm = 1e3 * (est.translation() - gt.translation()).norm();
    const double deg = AngleDeg(est.linear(), gt.linear());
    std::printf("[ figures  ] %s: %d views, rms %.3f px, position error %.3f mm, orientation error %.4f deg\n",
                c.sensors[s].id.c_str(), c.sensors[s].views, c.sensors[s].rms_px, mm, deg);
    worst_mm = std::max(worst_mm, mm);
    worst_deg = std::max(worst_deg, deg);
    EXPECT_GE(c.sensors[s].views, 3);
  }
  std::printf("[ figures  ] rig: %d frames, %d views, rms %.3f px, %d iterations; worst %.3f mm, %.4f deg\n",
              c.frames_used, c.observations, c.rms_px, c.iterations, worst_mm, worst_deg);
  EXPECT_LT(worst_mm, 1.0);
  EXPECT_LT(worst_deg, 0.05);
  // The residual is the corner noise (0.15 px per axis → ~0.21 px per corner).
  EXPECT_LT(c.rms_px, 0.3);
  EXPECT_GT(c.rms_px, 0.1);
  // The board poses come out too.
  for (size_t f = 0; f < take.world_T_board.size(); ++f) {
    if (!c.board_seen[f]) continue;
    EXPECT_LT((c.world_T_board[f].translation() - take.world_T_board[f].translation()).norm(), 0.002) << f;
  }

  // A 1 % depth scale error on two bars, recovered from the board plane in their depth images.
  std::mt19937 rng(3);
  for (int s : {1, 4}) {
    const double scale_error = s == 1 ? 0.01 : -0.01;
    const Sensor& gt = truth.sensors[s];
    DepthPlaneSamples samples;
    for (size_t f = 0; f < take.world_T_board.size(); ++f) {
      if (!take.detections[f][s].found || !c.board_seen[f]) continue;
      const Image<uint16_t> depth =
          RenderBoardDepth(board, gt.depth, gt.world_T_depth.inverse() * take.world_T_board[f], scale_error, &rng);
      CollectDepthPlaneSamples(board, gt.depth, c.rig.sensors[s].world_T_depth.inverse() * c.world_T_board[f], depth,
                               0.001, &samples);
    }
    ASSERT_OK_AND_ASSIGN(const DepthCorrection scale_only, FitDepthCorrection(samples));
    ASSERT_OK_AND_ASSIGN(const DepthCorrection with_offset, FitDepthCorrection(samples, true));
    const double error = std::abs(scale_only.scale - (1 + scale_error)) / (1 + scale_error);
    std::printf("[ figures  ] %s depth: true scale %.4f, estimated %.5f (error %.4f %%) from %d pixels, rms %.2f mm; "
                "with offset: %.5f, %.2f mm\n",
                gt.id.c_str(), 1 + scale_error, scale_only.scale, 100 * error, scale_only.samples,
                1e3 * scale_only.rms_m, with_offset.scale, 1e3 * with_offset.offset_m);
    EXPECT_LT(error, 0.001);
    EXPECT_NEAR(with_offset.scale, 1 + scale_error, 0.003);
    EXPECT_NEAR(with_offset.offset_m, 0, 0.005);
  }
}

TEST(RigCalibrationTest, TheBoardOnTheFloorCanDefineTheWorld) {
  const Rig truth = RingRig();
  ASSERT_OK_AND_ASSIGN(const BoardSpec board, ParseBoardSpec("chessboard:9x6:0.06"));
  const Take take = SimulateTake(truth, board, 80, 0.15, 7);
  int frame = 0;
  while (std::none_of(take.detections[frame].begin(), take.detections[frame].end(),
                      [](const BoardDetection& d) { return d.found; }))
    ++frame;
  Rig start = truth;
  for (Sensor& s : start.sensors) s.world_T_depth = Transform::Identity();  // no pose is needed at all
  ASSERT_OK_AND_ASSIGN(const RigCalibration c,
                       CalibrateRigExtrinsics(board, start, take.detections, {.world_from_board_frame = frame}));
  // The true rig in the frame where that board lies on the floor.
  const Transform floor_T_world = BoardOnFloorPose() * take.world_T_board[frame].inverse();
  double worst_mm = 0, worst_deg = 0;
  for (size_t s = 0; s < truth.sensors.size(); ++s) {
    const Transform expected = floor_T_world * truth.sensors[s].world_T_depth;
    worst_mm = std::max(worst_mm, 1e3 * (c.rig.sensors[s].world_T_depth.translation() - expected.translation()).norm());
    worst_deg = std::max(worst_deg, AngleDeg(c.rig.sensors[s].world_T_depth.linear(), expected.linear()));
  }
  std::printf("[ figures  ] world from the board of frame %d: worst %.3f mm, %.4f deg\n", frame, worst_mm, worst_deg);
  EXPECT_LT(worst_mm, 3.0);
  EXPECT_LT(worst_deg, 0.05);
  EXPECT_LT((c.world_T_board[frame].matrix() - BoardOnFloorPose().matrix()).cwiseAbs().maxCoeff(), 1e-9);
  // Face up: the board's +z (into the board) points down, and +Y is up.
  EXPECT_NEAR(BoardOnFloorPose().linear().col(2).y(), -1.0, 1e-12);
  EXPECT_NEAR(BoardOnFloorPose().linear().determinant(), 1.0, 1e-12);
}

TEST(RigCalibrationTest, MissingViewsNameTheSensor) {
  const Rig truth = RingRig();
  ASSERT_OK_AND_ASSIGN(const BoardSpec board, ParseBoardSpec("chessboard:9x6:0.06"));
  Take take = SimulateTake(truth, board, 40, 0.15, 11);
  for (auto& row : take.detections) row[5] = BoardDetection{.found = false, .reason = "not visible"};
  const Result<RigCalibration> r = CalibrateRigExtrinsics(board, truth, take.detections);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("sensor 'bar5' saw the board in 0 frames, at least 3 are needed"));
  const Result<RigCalibration> anchor = CalibrateRigExtrinsics(board, truth, take.detections, {.anchor_sensor = 9});
  ASSERT_FALSE(anchor.ok());
  EXPECT_THAT(anchor.status().message(), HasSubstr("anchor sensor 9"));
  const Result<DepthCorrection> empty = FitDepthCorrection({});
  ASSERT_FALSE(empty.ok());
  EXPECT_THAT(empty.status().message(), HasSubstr("0 depth pixels on the board"));
}

// FitDepthToColor against exact synthetic planes: points drawn on planes of the colour frame,
// moved into a depth frame by a known color_T_depth and shrunk by a known depth scale, are put
// back exactly; too few planes, or planes that all face one way, are refused with the reason.
TEST(RigCalibrationTest, DepthToColourComesBackFromExactBoardPlanes) {
  const Transform truth = MakeTransform(Eigen::Vector3d(0.01, -0.02, 0.015), Eigen::Vector3d(-0.032, 0.004, 0.011));
  const double scale = 1.008;  // the depth reads 0.8 % long
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1, 1);
  auto planes_facing = [&](double spread_rad, int count) {
    std::vector<BoardPlaneObservation> planes;
    for (int k = 0; k < count; ++k) {
      BoardPlaneObservation o;
      const Eigen::Vector3d n =
          (Eigen::Vector3d(spread_rad * u(rng), spread_rad * u(rng), -1.0)).normalized();  // facing the camera
      const Eigen::Vector3d centre(0.3 * u(rng), 0.2 * u(rng), 2.5 + 0.4 * u(rng));
      o.normal_color = n;
      o.offset_m = n.dot(centre);
      const Eigen::Vector3d a = n.unitOrthogonal(), b = n.cross(a);
      for (int i = 0; i < 200; ++i) {
        const Eigen::Vector3d x = centre + 0.3 * u(rng) * a + 0.3 * u(rng) * b;  // on the plane, colour frame
        o.points_depth.push_back(scale * (truth.inverse() * x));
      }
      planes.push_back(std::move(o));
    }
    return planes;
  };
  ASSERT_OK_AND_ASSIGN(const DepthToColorFit fit, FitDepthToColor(planes_facing(0.6, 8), Transform::Identity()));
  EXPECT_EQ(fit.planes, 8);
  EXPECT_EQ(fit.points, 1600);
  EXPECT_LT(1e3 * (fit.color_T_depth.translation() - truth.translation()).norm(), 1e-4);
  EXPECT_LT(AngleDeg(fit.color_T_depth.linear(), truth.linear()), 1e-5);
  EXPECT_NEAR(fit.depth_scale, scale, 1e-8);
  EXPECT_LT(fit.rms_m, 1e-9);

  const Result<DepthToColorFit> two = FitDepthToColor(planes_facing(0.6, 2), Transform::Identity());
  ASSERT_FALSE(two.ok());
  EXPECT_THAT(two.status().message(), HasSubstr("in 2 frame(s)"));
  const Result<DepthToColorFit> flat = FitDepthToColor(planes_facing(0.01, 8), Transform::Identity());
  ASSERT_FALSE(flat.ok());
  EXPECT_THAT(flat.status().message(), HasSubstr("tilt and turn the board more"));
}

}  // namespace
}  // namespace holocap::calib
