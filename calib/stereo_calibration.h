// Extrinsics of a camera pair from simultaneous views of a planar target (cv::stereoCalibrate):
// the right camera's pose relative to the left one, the baseline and the reprojection error over
// both images of every pair. The intrinsics normally come from CalibrateIntrinsics of each camera
// and stay fixed; with refine_intrinsics they are refined jointly.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(calib::StereoCalibration s,
//                            calib::CalibrateStereo(board, left_views, right_views, left.camera, right.camera));
//   spdlog::info("baseline {:.1f} mm, rms {:.2f} px", 1e3 * s.baseline_m, s.rms_px);
#pragma once

#include <string>
#include <vector>

#include "calib/intrinsics_calibration.h"
#include "core/camera_model.h"
#include "core/se3.h"
#include "core/status.h"

namespace holocap::calib {

struct StereoOptions {
  bool refine_intrinsics = false;  // cv::CALIB_USE_INTRINSIC_GUESS instead of cv::CALIB_FIX_INTRINSIC
  int min_pairs = 3;               // pairs with the board in both images
  int min_common_corners = 6;      // ChArUco: corners seen in both images of a pair
};

struct StereoCalibration {
  CameraModel left, right;  // as given, or refined
  // Left-camera point → right-camera frame (x_r = R x_l + T, cv::stereoCalibrate's R and T), metres.
  Transform right_T_left = Transform::Identity();
  double baseline_m = 0;  // |T|
  double rms_px = 0;      // over both images of all used pairs
  int pairs_used = 0;
  std::vector<std::string> pair_names;  // used pairs, "left01.jpg+right01.jpg"
  std::vector<double> pair_rms_px;      // RMS of each used pair, both images
  std::vector<std::string> rejected;    // "NAME: reason" for every pair not used
};

// left[i] and right[i] are the same instant. kInvalidArgument for lists of different lengths,
// fewer than options.min_pairs usable pairs (naming the rejected ones), views whose image size
// differs from the camera's, or a solve that fails.
Result<StereoCalibration> CalibrateStereo(const BoardSpec& board, const std::vector<BoardView>& left,
                                          const std::vector<BoardView>& right, const CameraModel& left_camera,
                                          const CameraModel& right_camera, const StereoOptions& options = {});

// The pair in cv::FileStorage YAML, the layout of OpenCV's stereo_calib sample (M1 D1 M2 D2 R T,
// image_width, image_height, rms, baseline_m). docs/formats.md.
std::string StereoToOpenCvYaml(const StereoCalibration& stereo);

}  // namespace holocap::calib
