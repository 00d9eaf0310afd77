// Intrinsic calibration of one camera from views of a planar target (Zhang's method through
// cv::calibrateCamera): pinhole plus Brown–Conrady k1 k2 p1 p2 k3, per-view reprojection errors,
// the board pose in every used view and a report of how well the views cover the image.
// Unusable input — too few views with a board, or views that all show the board at the same
// orientation (the focal length then cannot be told apart from the distance) — is an error that
// says what is missing.
//
// Example usage:
//   std::vector<calib::BoardView> views;
//   for (const std::string& f : files) {
//     HOLOCAP_ASSIGN_OR_RETURN(calib::BoardDetection d, calib::DetectBoardInFile(board, f));
//     views.push_back({f, std::move(d)});
//   }
//   HOLOCAP_ASSIGN_OR_RETURN(calib::IntrinsicsCalibration c, calib::CalibrateIntrinsics(board, views));
//   HOLOCAP_RETURN_IF_ERROR(calib::SaveOpenCvIntrinsics(c, board, "cam.yaml"));
#pragma once

#include <array>
#include <string>
#include <vector>

#include "calib/board_detection.h"
#include "calib/board_spec.h"
#include "core/camera_model.h"
#include "core/se3.h"
#include "core/status.h"

namespace holocap::calib {

struct BoardView {
  std::string name;  // file name or label, used in reports
  BoardDetection detection;
};

struct IntrinsicsOptions {
  bool fix_aspect_ratio = false;  // fx = fy (cv::CALIB_FIX_ASPECT_RATIO)
  bool zero_tangent = false;      // p1 = p2 = 0 (cv::CALIB_ZERO_TANGENT_DIST)
  bool fix_k3 = false;            // k3 = 0 (cv::CALIB_FIX_K3): narrow lenses, few views
  int min_views = 3;              // views with a board needed to calibrate
  // The board normals of the used views must spread by at least this much (largest angle between
  // two views' normals), else the motion is degenerate.
  double min_tilt_spread_deg = 5.0;
  int coverage_cols = 8;  // image grid of the coverage report
  int coverage_rows = 6;
};

struct ViewResult {
  std::string name;
  bool used = false;
  std::string reason;  // why the view was not used
  int corners = 0;
  double rms_px = 0;  // reprojection RMS of this view (used views)
  // Largest corner residual of this view: a value far above rms_px points at one mis-detected or
  // blurred corner.
  double max_residual_px = 0;
  Transform camera_T_board = Transform::Identity();  // board frame → camera frame (used views)
};

struct CoverageReport {
  int cols = 0, rows = 0;
  std::vector<int> counts;     // corners per cell, row-major from the top-left
  double cells_fraction = 0;   // cells holding at least one corner
  double border_fraction = 0;  // the same over the outer ring of cells, where distortion is largest
  // The regions of a 3×3 split of the image without a corner, e.g. {"top-left", "right"}.
  std::vector<std::string> empty_regions;
};

struct IntrinsicsCalibration {
  CameraModel camera;
  double rms_px = 0;        // over all corners of all used views
  int views_used = 0;
  int views_rejected = 0;
  std::vector<ViewResult> views;  // one per input view, same order
  CoverageReport coverage;
  double tilt_spread_deg = 0;     // largest angle between two used views' board normals
  // One-sigma uncertainties from cv::calibrateCamera (fx, fy, cx, cy in pixels; then the
  // distortion coefficients).
  double fx_std_px = 0, fy_std_px = 0, cx_std_px = 0, cy_std_px = 0;
  std::array<double, 5> dist_std{};
};

// Views whose detection was not found are kept as rejected with the detector's reason. Errors:
// kInvalidArgument for views of different image sizes, fewer than options.min_views usable views,
// degenerate motion, or a solve that fails; each message names what is missing.
Result<IntrinsicsCalibration> CalibrateIntrinsics(const BoardSpec& board, const std::vector<BoardView>& views,
                                                  const IntrinsicsOptions& options = {});

// Coverage of the image by the corners of `views` (those with found detections).
CoverageReport ComputeCoverage(const std::vector<BoardView>& views, int width, int height, int cols, int rows);

// The result in cv::FileStorage YAML layout ("%YAML:1.0"; camera_matrix, distortion_coefficients,
// image_width, image_height, plus board, rms and per-view errors): the file that OpenCV's
// calibration sample writes and calib::ImportOpenCvCalibration reads. docs/formats.md.
std::string IntrinsicsToOpenCvYaml(const IntrinsicsCalibration& calibration, const BoardSpec& board);
// Writes it atomically (core/file_io.h). kDataLoss when the write fails.
Status SaveOpenCvIntrinsics(const IntrinsicsCalibration& calibration, const BoardSpec& board,
                            const std::string& path);

}  // namespace holocap::calib
