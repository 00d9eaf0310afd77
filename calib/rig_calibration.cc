#include "calib/rig_calibration.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <fmt/format.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

namespace holocap::calib {
namespace {

// A pose as Ceres parameters: angle-axis rotation, then translation.
struct Pose6 {
  double p[6] = {0, 0, 0, 0, 0, 0};
};

Pose6 ToPose6(const Transform& t) {
  Pose6 out;
  const Eigen::AngleAxisd aa(t.linear());
  const Eigen::Vector3d w = aa.angle() * aa.axis();
  for (int i = 0; i < 3; ++i) {
    out.p[i] = w[i];
    out.p[3 + i] = t.translation()[i];
  }
  return out;
}

Transform FromPose6(const Pose6& p) {
  const Eigen::Vector3d w(p.p[0], p.p[1], p.p[2]);
  Transform t = Transform::Identity();
  t.linear() = w.norm() > 0 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix() : Eigen::Matrix3d::Identity();
  t.translation() = Eigen::Vector3d(p.p[3], p.p[4], p.p[5]);
  return t;
}

// Corner X (board frame) → pixel of a camera at color_T_world, board at world_T_board; pinhole
// plus Brown–Conrady as core/camera_model.h.
struct CornerResidual {
  CornerResidual(const CameraModel& c, const Eigen::Vector3d& x, const Eigen::Vector2d& uv) : cam(c), X(x), obs(uv) {}

  template <typename T>
  bool operator()(const T* color_T_world, const T* world_T_board, T* residual) const {
    const T xb[3] = {T(X.x()), T(X.y()), T(X.z())};
    T xw[3], xc[3];
    ceres::AngleAxisRotatePoint(world_T_board, xb, xw);
    for (int i = 0; i < 3; ++i) xw[i] += world_T_board[3 + i];
    ceres::AngleAxisRotatePoint(color_T_world, xw, xc);
    for (int i = 0; i < 3; ++i) xc[i] += color_T_world[3 + i];
    const T x = xc[0] / xc[2], y = xc[1] / xc[2];
    T xd = x, yd = y;
    if (!cam.distortion.IsNone()) {
      const double* k = cam.distortion.k.data();
      const T r2 = x * x + y * y;
      const T radial = T(1) + k[0] * r2 + k[1] * r2 * r2 + k[4] * r2 * r2 * r2;
      xd = x * radial + T(2 * k[2]) * x * y + k[3] * (r2 + T(2) * x * x);
      yd = y * radial + k[2] * (r2 + T(2) * y * y) + T(2 * k[3]) * x * y;
    }
    residual[0] = T(cam.fx) * xd + T(cam.cx) - T(obs.x());
    residual[1] = T(cam.fy) * yd + T(cam.cy) - T(obs.y());
    return true;
  }

  const CameraModel& cam;
  Eigen::Vector3d X;
  Eigen::Vector2d obs;
};

// Solves to tight tolerances on one thread (the calibration problems are small; results repeat
// exactly).
ceres::Solver::Summary SolveTightly(ceres::Problem* problem, ceres::LinearSolverType solver, int max_iterations) {
  ceres::Solver::Options options;
  options.linear_solver_type = solver;
  options.max_num_iterations = max_iterations;
  options.function_tolerance = 1e-12;
  options.parameter_tolerance = 1e-12;
  options.gradient_tolerance = 1e-14;
  options.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(options, problem, &summary);
  return summary;
}

// Board pose in a camera by PnP (iterative, from the homography start).
bool SolveBoardPose(const CameraModel& cam, const std::vector<Eigen::Vector3d>& object, const BoardDetection& d,
                    Transform* camera_T_board) {
  std::vector<cv::Point3d> op;
  std::vector<cv::Point2d> ip;
  for (size_t k = 0; k < d.ids.size(); ++k) {
    const Eigen::Vector3d& p = object[d.ids[k]];
    op.emplace_back(p.x(), p.y(), p.z());
    ip.emplace_back(d.corners_px[k].x(), d.corners_px[k].y());
  }
  const cv::Mat K = (cv::Mat_<double>(3, 3) << cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  cv::Mat dist(5, 1, CV_64F);
  for (int i = 0; i < 5; ++i) dist.at<double>(i) = cam.distortion.IsNone() ? 0.0 : cam.distortion.k[i];
  cv::Mat rvec, tvec;
  try {
    if (!cv::solvePnP(op, ip, K, dist, rvec, tvec, false, cv::SOLVEPNP_IPPE)) return false;
    cv::solvePnPRefineLM(op, ip, K, dist, rvec, tvec);
  } catch (const cv::Exception&) {
    return false;
  }
  cv::Mat r;
  cv::Rodrigues(rvec, r);
  *camera_T_board = Transform::Identity();
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) camera_T_board->linear()(a, b) = r.at<double>(a, b);
    camera_T_board->translation()(a) = tvec.at<double>(a);
  }
  return camera_T_board->translation().z() > 0;
}

}  // namespace

Transform BoardOnFloorPose() {
  // Board z points into the board, so face up means board z = world −Y.
  Transform t = Transform::Identity();
  t.linear() << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  return t;
}

Result<RigCalibration> CalibrateRigExtrinsics(const BoardSpec& board, const Rig& rig,
                                              const std::vector<std::vector<BoardDetection>>& detections,
                                              const RigCalibrationOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(board.Validate());
  HOLOCAP_RETURN_IF_ERROR(rig.Validate().WithContext("calibrate rig: input rig"));
  const int n_sensors = static_cast<int>(rig.sensors.size());
  const int n_frames = static_cast<int>(detections.size());
  if (options.anchor_sensor < 0 || options.anchor_sensor >= n_sensors)
    return InvalidArgumentError(fmt::format("calibrate rig: anchor sensor {} is outside the rig's {} sensors",
                                            options.anchor_sensor, n_sensors));
  const std::vector<Eigen::Vector3d> object = board.ObjectPoints();

  if (options.world_from_board_frame >= n_frames)
    return InvalidArgumentError(fmt::format("calibrate rig: world frame {} is outside the take's {} frames",
                                            options.world_from_board_frame, n_frames));
  // Per-view PnP.
  std::vector<std::vector<Transform>> color_T_board(n_frames, std::vector<Transform>(n_sensors));
  std::vector<std::vector<bool>> seen(n_frames, std::vector<bool>(n_sensors, false));
  std::vector<int> views(n_sensors, 0);
  for (int f = 0; f < n_frames; ++f) {
    if (static_cast<int>(detections[f].size()) != n_sensors)
      return InvalidArgumentError(fmt::format("calibrate rig: frame {} has {} detections, the rig {} sensors", f,
                                              detections[f].size(), n_sensors));
    for (int s = 0; s < n_sensors; ++s) {
      const BoardDetection& d = detections[f][s];
      if (!d.found) continue;
      const CameraModel& cam = rig.sensors[s].color;
      if (d.image_width != cam.width || d.image_height != cam.height)
        return InvalidArgumentError(fmt::format("calibrate rig: frame {} sensor '{}': the colour image is {}x{} but "
                                                "rig.yaml says {}x{}",
                                                f, rig.sensors[s].id, d.image_width, d.image_height, cam.width,
                                                cam.height));
      if (!SolveBoardPose(cam, object, d, &color_T_board[f][s])) continue;
      seen[f][s] = true;
      ++views[s];
    }
  }
  for (int s = 0; s < n_sensors; ++s)
    if (views[s] < options.min_views_per_sensor)
      return InvalidArgumentError(fmt::format(
          "calibrate rig: sensor '{}' saw the board in {} frames, at least {} are needed; move the board through its "
          "view (facing it) as well as through the views of its neighbours",
          rig.sensors[s].id, views[s], options.min_views_per_sensor));

  // Initial poses: chain PnP through co-visible frames, starting from the anchor.
  std::vector<bool> known_sensor(n_sensors, false), known_frame(n_frames, false);
  std::vector<Transform> world_T_color(n_sensors), world_T_board(n_frames, Transform::Identity());
  known_sensor[options.anchor_sensor] = true;
  world_T_color[options.anchor_sensor] = rig.sensors[options.anchor_sensor].world_T_color();
  for (bool changed = true; changed;) {
    changed = false;
    for (int f = 0; f < n_frames; ++f) {
      if (known_frame[f]) continue;
      for (int s = 0; s < n_sensors && !known_frame[f]; ++s)
        if (seen[f][s] && known_sensor[s]) {
          world_T_board[f] = world_T_color[s] * color_T_board[f][s];
          known_frame[f] = changed = true;
        }
    }
    for (int s = 0; s < n_sensors; ++s) {
      if (known_sensor[s]) continue;
      for (int f = 0; f < n_frames && !known_sensor[s]; ++f)
        if (seen[f][s] && known_frame[f]) {
          world_T_color[s] = world_T_board[f] * color_T_board[f][s].inverse();
          known_sensor[s] = changed = true;
        }
    }
  }
  for (int s = 0; s < n_sensors; ++s)
    if (!known_sensor[s])
      return InvalidArgumentError(fmt::format(
          "calibrate rig: sensor '{}' never sees the board in a frame that links it to sensor '{}' (through any chain "
          "of sensors); show the board to it and a neighbour at the same time",
          rig.sensors[s].id, rig.sensors[options.anchor_sensor].id));

  // Bundle adjustment.
  std::vector<Pose6> cam_params(n_sensors), board_params(n_frames);
  for (int s = 0; s < n_sensors; ++s) cam_params[s] = ToPose6(world_T_color[s].inverse());
  for (int f = 0; f < n_frames; ++f) board_params[f] = ToPose6(world_T_board[f]);
  // One solve over the active views; then views whose RMS is far above the rest (a corner
  // mis-detected, a grazing view) are dropped and the adjustment is run again from there.
  std::vector<std::vector<bool>> active(n_frames, std::vector<bool>(n_sensors, false));
  for (int f = 0; f < n_frames; ++f)
    for (int s = 0; s < n_sensors; ++s) active[f][s] = seen[f][s] && known_frame[f];
  auto view_rms = [&](int f, int s) {
    const BoardDetection& d = detections[f][s];
    const Transform cb = FromPose6(cam_params[s]) * FromPose6(board_params[f]);
    double sq = 0;
    for (size_t k = 0; k < d.ids.size(); ++k)
      sq += (rig.sensors[s].color.Project(cb * object[d.ids[k]]) - d.corners_px[k]).squaredNorm();
    return std::sqrt(sq / std::max<size_t>(1, d.ids.size()));
  };
  int observations = 0, corners = 0, iterations = 0, dropped = 0;
  for (int pass = 0; pass < 2; ++pass) {
    ceres::Problem problem;
    observations = corners = 0;
    for (int f = 0; f < n_frames; ++f)
      for (int s = 0; s < n_sensors; ++s) {
        if (!active[f][s]) continue;
        ++observations;
        const BoardDetection& d = detections[f][s];
        for (size_t k = 0; k < d.ids.size(); ++k) {
          auto* cost = new ceres::AutoDiffCostFunction<CornerResidual, 2, 6, 6>(
              new CornerResidual(rig.sensors[s].color, object[d.ids[k]], d.corners_px[k]));
          problem.AddResidualBlock(cost, new ceres::HuberLoss(options.huber_px), cam_params[s].p, board_params[f].p);
          ++corners;
        }
      }
    problem.SetParameterBlockConstant(cam_params[options.anchor_sensor].p);
    const ceres::Solver::Summary summary = SolveTightly(&problem, ceres::SPARSE_SCHUR, options.max_iterations);
    if (!summary.IsSolutionUsable())
      return InternalError(fmt::format("calibrate rig: the bundle adjustment failed: {}", summary.message));
    iterations += static_cast<int>(summary.iterations.size());
    if (pass == 1 || options.outlier_view_factor <= 0) break;
    std::vector<double> all;
    for (int f = 0; f < n_frames; ++f)
      for (int s = 0; s < n_sensors; ++s)
        if (active[f][s]) all.push_back(view_rms(f, s));
    std::nth_element(all.begin(), all.begin() + all.size() / 2, all.end());
    const double limit = std::max(options.min_outlier_rms_px, options.outlier_view_factor * all[all.size() / 2]);
    std::vector<int> remaining(n_sensors, 0);
    for (int f = 0; f < n_frames; ++f)
      for (int s = 0; s < n_sensors; ++s) remaining[s] += active[f][s];
    for (int f = 0; f < n_frames; ++f)
      for (int s = 0; s < n_sensors; ++s) {
        if (!active[f][s] || view_rms(f, s) <= limit || remaining[s] <= options.min_views_per_sensor) continue;
        // Keep the frame linked to at least one other active view.
        int others = 0;
        for (int t = 0; t < n_sensors; ++t) others += t != s && active[f][t];
        if (others == 0) continue;
        active[f][s] = false;
        --remaining[s];
        ++dropped;
      }
    if (dropped == 0) break;
  }

  // Gauge: re-express everything so the chosen frame's board lies on the floor.
  Transform new_T_old = Transform::Identity();
  if (options.world_from_board_frame >= 0) {
    const int f = options.world_from_board_frame;
    bool any = false;
    for (int s = 0; s < n_sensors; ++s) any = any || active[f][s];
    if (!any)
      return InvalidArgumentError(fmt::format("calibrate rig: the world is to be defined by the board in frame {}, but "
                                              "no sensor saw it there; pick a frame with the board on the floor in view",
                                              f));
    new_T_old = BoardOnFloorPose() * FromPose6(board_params[f]).inverse();
  }
  for (int s = 0; s < n_sensors; ++s) cam_params[s] = ToPose6(FromPose6(cam_params[s]) * new_T_old.inverse());
  for (int f = 0; f < n_frames; ++f) board_params[f] = ToPose6(new_T_old * FromPose6(board_params[f]));

  RigCalibration out;
  out.rig = rig;
  out.iterations = iterations;
  out.observations = observations;
  out.views_dropped = dropped;
  out.world_T_board.resize(n_frames, Transform::Identity());
  out.board_seen = known_frame;
  for (int f = 0; f < n_frames; ++f) {
    if (known_frame[f]) out.world_T_board[f] = FromPose6(board_params[f]);
    out.frames_used += known_frame[f];
  }
  double total_sq = 0;
  for (int s = 0; s < n_sensors; ++s) {
    Sensor& sensor = out.rig.sensors[s];
    const Transform wc = FromPose6(cam_params[s]).inverse();
    sensor.world_T_depth = wc * sensor.color_T_depth;
    SensorCalibrationReport r;
    r.id = sensor.id;
    r.views = views[s];
    double sq = 0;
    int n = 0;
    for (int f = 0; f < n_frames; ++f) {
      if (!active[f][s]) continue;
      const BoardDetection& d = detections[f][s];
      const Transform cb = wc.inverse() * out.world_T_board[f];
      for (size_t k = 0; k < d.ids.size(); ++k) {
        sq += (sensor.color.Project(cb * object[d.ids[k]]) - d.corners_px[k]).squaredNorm();
        ++n;
      }
    }
    r.rms_px = n ? std::sqrt(sq / n) : 0.0;
    total_sq += sq;
    out.sensors.push_back(r);
  }
  out.rms_px = corners ? std::sqrt(total_sq / corners) : 0.0;
  return out;
}

namespace {

// Calls fn(ray at z = 1, predicted z, measured z) for every depth pixel inside the board's corner
// area where `camera_T_board` puts it, whose measurement is within `gate_fraction` of the plane's
// depth (occluders and flying pixels are left out).
template <class Fn>
void ForEachBoardDepthPixel(const BoardSpec& board, const CameraModel& camera, const Transform& camera_T_board,
                            const Image<uint16_t>& depth, double unit_m, double gate_fraction, Fn fn) {
  if (depth.empty()) return;
  // The corner area: the rectangle spanned by the board's corners, in board coordinates.
  const std::vector<Eigen::Vector3d> object = board.ObjectPoints();
  Eigen::Vector2d lo = object.front().head<2>(), hi = lo;
  for (const Eigen::Vector3d& p : object) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  const Eigen::Vector3d n = camera_T_board.linear().col(2);  // plane normal, camera frame
  const Eigen::Vector3d o = camera_T_board.translation();
  const Transform board_T_camera = camera_T_board.inverse();
  // Bounding box of the projected corners of the area.
  Eigen::Vector2d bb_lo(1e30, 1e30), bb_hi(-1e30, -1e30);
  for (const Eigen::Vector2d& c : {lo, hi, Eigen::Vector2d(lo.x(), hi.y()), Eigen::Vector2d(hi.x(), lo.y())}) {
    const Eigen::Vector3d p = camera_T_board * Eigen::Vector3d(c.x(), c.y(), 0);
    if (p.z() <= 0) return;
    const Eigen::Vector2d uv = camera.Project(p);
    bb_lo = bb_lo.cwiseMin(uv);
    bb_hi = bb_hi.cwiseMax(uv);
  }
  const int x0 = std::max(0, static_cast<int>(std::floor(bb_lo.x()))), x1 = std::min(depth.width() - 1, static_cast<int>(std::ceil(bb_hi.x())));
  const int y0 = std::max(0, static_cast<int>(std::floor(bb_lo.y()))), y1 = std::min(depth.height() - 1, static_cast<int>(std::ceil(bb_hi.y())));
  for (int y = y0; y <= y1; ++y)
    for (int x = x0; x <= x1; ++x) {
      const uint16_t d = depth.at(x, y);
      if (d == 0) continue;
      const Eigen::Vector3d ray = camera.Unproject(Eigen::Vector2d(x, y), 1.0);  // z = 1
      const double denom = n.dot(ray);
      if (std::abs(denom) < 1e-6) continue;
      const double z = n.dot(o) / denom;
      if (z <= 0) continue;
      const Eigen::Vector3d pb = board_T_camera * (ray * z);
      if (pb.x() < lo.x() || pb.x() > hi.x() || pb.y() < lo.y() || pb.y() > hi.y()) continue;
      const double measured = d * unit_m;
      if (std::abs(measured - z) > gate_fraction * z) continue;
      fn(ray, z, measured);
    }
}

}  // namespace

void CollectDepthPlaneSamples(const BoardSpec& board, const CameraModel& camera, const Transform& camera_T_board,
                              const Image<uint16_t>& depth, double unit_m, DepthPlaneSamples* samples,
                              double gate_fraction) {
  ForEachBoardDepthPixel(board, camera, camera_T_board, depth, unit_m, gate_fraction,
                         [&](const Eigen::Vector3d&, double predicted, double measured) {
                           samples->predicted_m.push_back(predicted);
                           samples->measured_m.push_back(measured);
                         });
}

void CollectBoardPlanePoints(const BoardSpec& board, const CameraModel& depth_camera, const Transform& depth_T_board,
                             const Transform& color_T_board, const Image<uint16_t>& depth, double unit_m,
                             BoardPlaneObservation* observation, double gate_fraction) {
  observation->normal_color = color_T_board.linear().col(2);
  observation->offset_m = observation->normal_color.dot(color_T_board.translation());
  ForEachBoardDepthPixel(board, depth_camera, depth_T_board, depth, unit_m, gate_fraction,
                         [&](const Eigen::Vector3d& ray, double, double measured) {
                           observation->points_depth.push_back(ray * measured);
                         });
}

namespace {

// n · (R (s p) + t) − offset for one depth point p on a plane (n, offset) of the colour frame.
struct PlanePointResidual {
  PlanePointResidual(const Eigen::Vector3d& n, double offset, const Eigen::Vector3d& p)
      : n(n), offset(offset), p(p), weight(1.0 / std::max(0.01, p.z() * p.z())) {}
  template <typename T>
  bool operator()(const T* color_T_depth, const T* scale, T* residual) const {
    const T x[3] = {scale[0] * p.x(), scale[0] * p.y(), scale[0] * p.z()};
    T y[3];
    ceres::AngleAxisRotatePoint(color_T_depth, x, y);
    // Weighted by 1/σ(z) with σ ∝ z² (structured-light / ToF axial noise, the simulator's model),
    // in metres at 1 m.
    residual[0] = (T(n.x()) * (y[0] + color_T_depth[3]) + T(n.y()) * (y[1] + color_T_depth[4]) +
                   T(n.z()) * (y[2] + color_T_depth[5]) - T(offset)) * T(weight);
    return true;
  }
  Eigen::Vector3d n;
  double offset;
  Eigen::Vector3d p;
  double weight;
};

}  // namespace

Result<DepthToColorFit> FitDepthToColor(const std::vector<BoardPlaneObservation>& planes, const Transform& initial,
                                        double huber_m) {
  DepthToColorFit fit;
  Eigen::Matrix3d spread = Eigen::Matrix3d::Zero();
  for (const BoardPlaneObservation& o : planes) {
    if (o.points_depth.size() < 50) continue;
    ++fit.planes;
    fit.points += static_cast<int>(o.points_depth.size());
    spread += o.normal_color * o.normal_color.transpose();
  }
  if (fit.planes < 3)
    return InvalidArgumentError(fmt::format(
        "depth-to-colour: the depth camera saw the board in {} frame(s) with at least 50 pixels on it; at least 3 "
        "are needed (show the board to the depth camera in more frames)",
        fit.planes));
  spread /= fit.planes;
  fit.weakest_normal_spread = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(spread).eigenvalues()(0);
  if (fit.weakest_normal_spread < 0.01)
    return InvalidArgumentError(fmt::format(
        "depth-to-colour: the board's orientations do not spread (weakest eigenvalue of the normals' mean n n^T is "
        "{:.4f}, needs 0.01): tilt and turn the board more between frames",
        fit.weakest_normal_spread));
  Pose6 pose = ToPose6(initial);
  double scale = 1;
  ceres::Problem problem;
  for (const BoardPlaneObservation& o : planes) {
    if (o.points_depth.size() < 50) continue;
    for (const Eigen::Vector3d& p : o.points_depth)
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PlanePointResidual, 1, 6, 1>(
                                   new PlanePointResidual(o.normal_color, o.offset_m, p)),
                               new ceres::HuberLoss(huber_m), pose.p, &scale);
  }
  const ceres::Solver::Summary summary = SolveTightly(&problem, ceres::DENSE_QR, 100);
  if (!summary.IsSolutionUsable())
    return InternalError(fmt::format("depth-to-colour: the solve failed: {}", summary.message));
  fit.color_T_depth = FromPose6(pose);
  fit.depth_scale = 1.0 / scale;  // points were scaled by `scale` to reach the true plane
  double sq = 0;
  for (const BoardPlaneObservation& o : planes) {
    if (o.points_depth.size() < 50) continue;
    for (const Eigen::Vector3d& p : o.points_depth) {
      const double r = o.normal_color.dot(fit.color_T_depth * (scale * p)) - o.offset_m;
      sq += r * r;
    }
  }
  fit.rms_m = std::sqrt(sq / std::max(1, fit.points));
  return fit;
}

Result<DepthCorrection> FitDepthCorrection(const DepthPlaneSamples& samples, bool fit_offset) {
  const size_t n = samples.predicted_m.size();
  if (n < 100 || samples.measured_m.size() != n)
    return InvalidArgumentError(fmt::format("depth correction: {} depth pixels on the board, at least 100 are needed; "
                                            "show the board to the depth camera closer or in more frames",
                                            n));
  DepthCorrection c;
  c.samples = static_cast<int>(n);
  double zmin = 1e30, zmax = -1e30;
  for (double z : samples.predicted_m) {
    zmin = std::min(zmin, z);
    zmax = std::max(zmax, z);
  }
  if (fit_offset) {
    if (zmax - zmin < 0.1)
      return InvalidArgumentError(fmt::format("depth correction: the board covers depths {:.2f} … {:.2f} m only; a "
                                              "scale and an offset need at least 10 cm of range (show it near and far)",
                                              zmin, zmax));
    Eigen::Matrix2d a = Eigen::Matrix2d::Zero();
    Eigen::Vector2d b = Eigen::Vector2d::Zero();
    for (size_t i = 0; i < n; ++i) {
      const Eigen::Vector2d row(samples.predicted_m[i], 1.0);
      a += row * row.transpose();
      b += row * samples.measured_m[i];
    }
    const Eigen::Vector2d x = a.ldlt().solve(b);
    c.scale = x[0];
    c.offset_m = x[1];
  } else {
    double num = 0, den = 0;
    for (size_t i = 0; i < n; ++i) {
      num += samples.predicted_m[i] * samples.measured_m[i];
      den += samples.predicted_m[i] * samples.predicted_m[i];
    }
    c.scale = num / den;
  }
  double sq = 0;
  for (size_t i = 0; i < n; ++i) {
    const double r = samples.measured_m[i] - (c.scale * samples.predicted_m[i] + c.offset_m);
    sq += r * r;
  }
  c.rms_m = std::sqrt(sq / n);
  return c;
}

}  // namespace holocap::calib
