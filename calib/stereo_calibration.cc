#include "calib/stereo_calibration.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

namespace holocap::calib {
namespace {

cv::Mat CameraMatrix(const CameraModel& c) {
  return (cv::Mat_<double>(3, 3) << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
}

cv::Mat DistCoeffs(const CameraModel& c) {
  cv::Mat d(5, 1, CV_64F);
  for (int i = 0; i < 5; ++i) d.at<double>(i) = c.distortion.IsNone() ? 0.0 : c.distortion.k[i];
  return d;
}

CameraModel FromOpenCv(const cv::Mat& k, const cv::Mat& d, int width, int height) {
  return CameraModel::Pinhole(width, height, k.at<double>(0, 0), k.at<double>(1, 1), k.at<double>(0, 2),
                              k.at<double>(1, 2),
                              Distortion::BrownConrady(d.at<double>(0), d.at<double>(1), d.at<double>(2),
                                                       d.at<double>(3), d.at<double>(4)));
}

std::string SizeMismatch(const BoardView& v, const CameraModel& c, const char* side) {
  if (v.detection.image_width == c.width && v.detection.image_height == c.height) return "";
  return fmt::format("{}: the image is {}x{} but the {} camera is {}x{}", v.name, v.detection.image_width,
                     v.detection.image_height, side, c.width, c.height);
}

}  // namespace

Result<StereoCalibration> CalibrateStereo(const BoardSpec& board, const std::vector<BoardView>& left,
                                          const std::vector<BoardView>& right, const CameraModel& left_camera,
                                          const CameraModel& right_camera, const StereoOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(board.Validate());
  HOLOCAP_RETURN_IF_ERROR(left_camera.Validate().WithContext("calibrate stereo: left camera"));
  HOLOCAP_RETURN_IF_ERROR(right_camera.Validate().WithContext("calibrate stereo: right camera"));
  if (left.size() != right.size())
    return InvalidArgumentError(fmt::format("calibrate stereo: {} left and {} right images; give one right image per "
                                            "left image, taken at the same instant, in the same order",
                                            left.size(), right.size()));
  if (left_camera.width != right_camera.width || left_camera.height != right_camera.height)
    return InvalidArgumentError(fmt::format(
        "calibrate stereo: the left camera is {}x{} and the right one {}x{}; cv::stereoCalibrate needs one image size",
        left_camera.width, left_camera.height, right_camera.width, right_camera.height));
  const std::vector<Eigen::Vector3d> object = board.ObjectPoints();
  StereoCalibration out;
  std::vector<std::vector<cv::Point3f>> object_points;
  std::vector<std::vector<cv::Point2f>> left_points, right_points;
  for (size_t i = 0; i < left.size(); ++i) {
    const BoardView& l = left[i];
    const BoardView& r = right[i];
    const std::string name = l.name + "+" + r.name;
    if (!l.detection.found || !r.detection.found) {
      out.rejected.push_back(fmt::format("{}: {}", name, !l.detection.found ? l.name + ": " + l.detection.reason
                                                                            : r.name + ": " + r.detection.reason));
      continue;
    }
    if (std::string m = SizeMismatch(l, left_camera, "left"); !m.empty()) return InvalidArgumentError("calibrate stereo: " + m);
    if (std::string m = SizeMismatch(r, right_camera, "right"); !m.empty()) return InvalidArgumentError("calibrate stereo: " + m);
    std::map<int, cv::Point2f> right_by_id;
    for (size_t k = 0; k < r.detection.ids.size(); ++k)
      right_by_id[r.detection.ids[k]] = cv::Point2f(r.detection.corners_px[k].x(), r.detection.corners_px[k].y());
    std::vector<cv::Point3f> op;
    std::vector<cv::Point2f> lp, rp;
    for (size_t k = 0; k < l.detection.ids.size(); ++k) {
      const int id = l.detection.ids[k];
      const auto it = right_by_id.find(id);
      if (it == right_by_id.end() || id < 0 || id >= static_cast<int>(object.size())) continue;
      op.emplace_back(object[id].x(), object[id].y(), 0.0f);
      lp.emplace_back(l.detection.corners_px[k].x(), l.detection.corners_px[k].y());
      rp.push_back(it->second);
    }
    if (static_cast<int>(op.size()) < std::max(4, options.min_common_corners)) {
      out.rejected.push_back(fmt::format("{}: only {} corners seen in both images", name, op.size()));
      continue;
    }
    object_points.push_back(std::move(op));
    left_points.push_back(std::move(lp));
    right_points.push_back(std::move(rp));
    out.pair_names.push_back(name);
  }
  const int n = static_cast<int>(object_points.size());
  if (n < options.min_pairs) {
    std::string list;
    for (size_t i = 0; i < out.rejected.size() && i < 4; ++i) list += (i ? "; " : "") + out.rejected[i];
    return InvalidArgumentError(fmt::format(
        "calibrate stereo: too few pairs: the board was found in both images of {} of {} pairs, at least {} are needed; "
        "show the whole board to both cameras at once{}{}",
        n, left.size(), options.min_pairs, list.empty() ? "" : ". Rejected: ", list));
  }
  cv::Mat k1 = CameraMatrix(left_camera), d1 = DistCoeffs(left_camera);
  cv::Mat k2 = CameraMatrix(right_camera), d2 = DistCoeffs(right_camera);
  cv::Mat r, t, e, f, per_view;
  const int flags = options.refine_intrinsics ? cv::CALIB_USE_INTRINSIC_GUESS : cv::CALIB_FIX_INTRINSIC;
  try {
    out.rms_px = cv::stereoCalibrate(object_points, left_points, right_points, k1, d1, k2, d2,
                                     cv::Size(left_camera.width, left_camera.height), r, t, e, f, per_view, flags,
                                     cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-7));
  } catch (const cv::Exception& ex) {
    return InvalidArgumentError(fmt::format("calibrate stereo: cv::stereoCalibrate failed on {} pairs: {}", n, ex.what()));
  }
  if (!std::isfinite(out.rms_px) || !cv::checkRange(t) || !cv::checkRange(r))
    return InvalidArgumentError("calibrate stereo: the solve diverged; check that left[i] and right[i] were taken at "
                                "the same instant");
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) out.right_T_left.linear()(a, b) = r.at<double>(a, b);
    out.right_T_left.translation()(a) = t.at<double>(a);
  }
  out.baseline_m = out.right_T_left.translation().norm();
  out.left = FromOpenCv(k1, d1, left_camera.width, left_camera.height);
  out.right = FromOpenCv(k2, d2, right_camera.width, right_camera.height);
  out.pairs_used = n;
  for (int i = 0; i < n; ++i) {
    // per_view holds the left and right RMS of each pair.
    const double el = per_view.at<double>(i, 0), er = per_view.at<double>(i, 1);
    out.pair_rms_px.push_back(std::sqrt(0.5 * (el * el + er * er)));
  }
  return out;
}

std::string StereoToOpenCvYaml(const StereoCalibration& s) {
  cv::FileStorage fs(".yaml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
  fs << "image_width" << s.left.width;
  fs << "image_height" << s.left.height;
  fs << "M1" << CameraMatrix(s.left) << "D1" << DistCoeffs(s.left);
  fs << "M2" << CameraMatrix(s.right) << "D2" << DistCoeffs(s.right);
  cv::Mat r(3, 3, CV_64F), t(3, 1, CV_64F);
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) r.at<double>(a, b) = s.right_T_left.linear()(a, b);
    t.at<double>(a) = s.right_T_left.translation()(a);
  }
  fs << "R" << r << "T" << t;
  fs << "rms" << s.rms_px << "baseline_m" << s.baseline_m << "pairs_used" << s.pairs_used;
  return fs.releaseAndGetString();
}

}  // namespace holocap::calib
