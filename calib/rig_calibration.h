// Rig extrinsics from a target moved through the shared volume (issue #10 §3–4): every bar's
// colour camera sees a planar board in some frames; the colour-camera poses start from PnP chained
// over co-visible frames, then one bundle adjustment (Ceres, Huber loss) refines every camera pose
// and every board pose on the corner reprojection errors. world_T_depth follows through each
// sensor's color_T_depth. A per-bar depth scale and offset are then estimated from the board plane
// seen in the depth images.
//
// Example usage:
//   // detections[f][s]: sensor s's colour image of frame f (DetectBoard)
//   HOLOCAP_ASSIGN_OR_RETURN(calib::RigCalibration c,
//                            calib::CalibrateRigExtrinsics(board, rig, detections, {.anchor_sensor = 0}));
//   HOLOCAP_RETURN_IF_ERROR(calib::SaveRig(c.rig, "rig.yaml"));
#pragma once

#include <string>
#include <vector>

#include "calib/board_detection.h"
#include "calib/board_spec.h"
#include "calib/rig.h"
#include "core/camera_model.h"
#include "core/image.h"
#include "core/se3.h"
#include "core/status.h"

namespace holocap::calib {

struct RigCalibrationOptions {
  // This sensor keeps its world pose from the input rig and so defines the world frame (metres,
  // +Y up when the input pose was); every other sensor's input pose is ignored.
  int anchor_sensor = 0;
  int min_views_per_sensor = 3;  // frames in which a sensor must see the board
  double huber_px = 1.0;         // robust loss scale of the reprojection residuals
  int max_iterations = 200;
  // After a first adjustment, views whose RMS exceeds max(min_outlier_rms_px, this × the median
  // view RMS) are dropped (never below min_views_per_sensor per sensor, never a frame's last view)
  // and the adjustment is run again. 0 disables.
  double outlier_view_factor = 3.0;
  double min_outlier_rms_px = 1.0;
  // When >= 0: the world is defined by the target instead of the anchor's pose. The board of this
  // frame is taken to lie face up on the floor (BoardOnFloorPose: board x → world +x, board y →
  // world +z, its printed side up, +Y up, its origin at the world origin) and every pose is
  // re-expressed so. kInvalidArgument when no sensor saw the board in that frame.
  int world_from_board_frame = -1;
};

struct SensorCalibrationReport {
  std::string id;
  int views = 0;       // frames in which this sensor's colour camera saw the board
  double rms_px = 0;   // its reprojection RMS after the adjustment
};

struct RigCalibration {
  Rig rig;             // the input rig with world_T_depth replaced
  double rms_px = 0;   // over all corners of all used views
  int frames_used = 0;  // frames with the board in at least one calibrated sensor
  int observations = 0;  // (frame, sensor) views used
  int views_dropped = 0;  // views left out as outliers
  std::vector<SensorCalibrationReport> sensors;
  std::vector<Transform> world_T_board;  // per input frame (identity where unseen)
  std::vector<bool> board_seen;          // per input frame
  int iterations = 0;                    // Ceres iterations
};

// detections[f][s] is sensor s's colour-image detection in frame f (not found: not used).
// kInvalidArgument naming what is missing: a sensor with fewer than min_views_per_sensor views,
// a sensor never seen together with the anchor's chain, an anchor out of range, a detection whose
// image size is not the colour camera's.
Result<RigCalibration> CalibrateRigExtrinsics(const BoardSpec& board, const Rig& rig,
                                              const std::vector<std::vector<BoardDetection>>& detections,
                                              const RigCalibrationOptions& options = {});

// world_T_board of a board lying face up on the floor with its origin at the world origin.
Transform BoardOnFloorPose();

// Depth pixels on the board: measured depth against the depth the board plane predicts.
struct DepthPlaneSamples {
  std::vector<double> predicted_m;
  std::vector<double> measured_m;
};

// Adds the pixels of `depth` (counts of `unit_m` metres, 0 = no data) that fall inside the
// board's corner area seen by `camera` at `camera_T_board`, with a measurement within
// `gate_fraction` of the plane's depth (occluders and flying pixels are left out).
void CollectDepthPlaneSamples(const BoardSpec& board, const CameraModel& camera, const Transform& camera_T_board,
                              const Image<uint16_t>& depth, double unit_m, DepthPlaneSamples* samples,
                              double gate_fraction = 0.05);

struct DepthCorrection {
  double scale = 1;     // measured ≈ scale · true + offset_m
  double offset_m = 0;
  int samples = 0;
  double rms_m = 0;     // residual after the fit
};

// Least-squares fit of measured = scale · predicted + offset (offset fixed at 0 when
// `fit_offset` is false). kInvalidArgument with fewer than 100 samples or a depth range too
// narrow (< 10 cm) to tell scale from offset.
Result<DepthCorrection> FitDepthCorrection(const DepthPlaneSamples& samples, bool fit_offset = false);

// Depth→colour registration from the board (issue #10 §3), for sensors without a factory
// color_T_depth: the board plane is known in the colour frame from the adjustment, and the depth
// camera measures points on it; color_T_depth (and a depth scale, which would otherwise bias the
// translation along the view) is fitted by point-to-plane least squares (Ceres, Huber loss) over
// every frame in which both saw the board. Several board orientations are needed: one plane fixes
// only three of the six degrees of freedom.
struct BoardPlaneObservation {
  Eigen::Vector3d normal_color = Eigen::Vector3d::UnitZ();  // unit, colour frame
  double offset_m = 0;                                       // n · x = offset on the plane
  std::vector<Eigen::Vector3d> points_depth;                 // measured, depth frame
};

// The depth pixels inside the board's corner area, where `depth_T_board` (the current guess)
// puts it, with a measurement within `gate_fraction` of the predicted depth, back-projected to
// metres; the plane from `color_T_board`. Nothing is added when the board is behind the camera.
void CollectBoardPlanePoints(const BoardSpec& board, const CameraModel& depth_camera, const Transform& depth_T_board,
                             const Transform& color_T_board, const Image<uint16_t>& depth, double unit_m,
                             BoardPlaneObservation* observation, double gate_fraction = 0.05);

struct DepthToColorFit {
  Transform color_T_depth = Transform::Identity();
  double depth_scale = 1;  // measured ≈ scale · true (reported; calibrate rig's --depth-scale fits its own)
  int planes = 0;
  int points = 0;
  double rms_m = 0;        // point-to-plane residual after the fit
  double weakest_normal_spread = 0;  // smallest eigenvalue of the mean n nᵀ over the planes
};

// kInvalidArgument with fewer than 3 planes of at least 50 points, or normals that do not spread
// (weakest eigenvalue of the mean n nᵀ below 0.01: the board needs more tilt and turn between
// frames). `initial` starts the solve (the rig.yaml value).
Result<DepthToColorFit> FitDepthToColor(const std::vector<BoardPlaneObservation>& planes, const Transform& initial,
                                        double huber_m = 0.01);

}  // namespace holocap::calib
