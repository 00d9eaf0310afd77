#include "calib/intrinsics_calibration.h"

#include <fmt/format.h>

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "core/file_io.h"

namespace holocap::calib {
namespace {

constexpr double kPi = 3.14159265358979323846;

// The board normal in the camera frame from the view's homography, for a camera with focal length
// f and the principal point at the image centre. Only the spread of these normals is used, so a
// rough f is enough.
Eigen::Vector3d NormalFromHomography(const cv::Mat& h, double f, double cx, double cy) {
  Eigen::Matrix3d H;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) H(r, c) = h.at<double>(r, c);
  Eigen::Matrix3d k_inv;
  k_inv << 1 / f, 0, -cx / f, 0, 1 / f, -cy / f, 0, 0, 1;
  const Eigen::Matrix3d m = k_inv * H;
  const Eigen::Vector3d r1 = m.col(0).normalized(), r2 = m.col(1).normalized();
  return r1.cross(r2).normalized();
}

double LargestAngleDeg(const std::vector<Eigen::Vector3d>& normals) {
  double best = 0;
  for (size_t i = 0; i < normals.size(); ++i)
    for (size_t j = i + 1; j < normals.size(); ++j) {
      const double c = std::clamp(std::abs(normals[i].dot(normals[j])), 0.0, 1.0);
      best = std::max(best, std::acos(c) * 180 / kPi);
    }
  return best;
}

std::string RejectedList(const std::vector<ViewResult>& views) {
  std::string list;
  int shown = 0, rejected = 0;
  for (const ViewResult& v : views) {
    if (v.reason.empty()) continue;
    ++rejected;
    if (shown < 4) {
      list += fmt::format("{}{}: {}", shown ? "; " : "", v.name, v.reason);
      ++shown;
    }
  }
  if (rejected > shown) list += fmt::format("; and {} more", rejected - shown);
  return list;
}

}  // namespace

CoverageReport ComputeCoverage(const std::vector<BoardView>& views, int width, int height, int cols, int rows) {
  CoverageReport c;
  c.cols = std::max(1, cols);
  c.rows = std::max(1, rows);
  c.counts.assign(static_cast<size_t>(c.cols) * c.rows, 0);
  int regions[9] = {};
  for (const BoardView& v : views) {
    if (!v.detection.found || v.detection.image_width != width || v.detection.image_height != height) continue;
    for (const Eigen::Vector2d& p : v.detection.corners_px) {
      const double u = std::clamp((p.x() + 0.5) / width, 0.0, 0.999999);
      const double w = std::clamp((p.y() + 0.5) / height, 0.0, 0.999999);
      ++c.counts[static_cast<size_t>(w * c.rows) * c.cols + static_cast<size_t>(u * c.cols)];
      ++regions[static_cast<int>(w * 3) * 3 + static_cast<int>(u * 3)];
    }
  }
  int covered = 0, border = 0, border_covered = 0;
  for (int y = 0; y < c.rows; ++y)
    for (int x = 0; x < c.cols; ++x) {
      const bool hit = c.counts[static_cast<size_t>(y) * c.cols + x] > 0;
      covered += hit;
      if (x == 0 || y == 0 || x == c.cols - 1 || y == c.rows - 1) {
        ++border;
        border_covered += hit;
      }
    }
  c.cells_fraction = static_cast<double>(covered) / c.counts.size();
  c.border_fraction = border ? static_cast<double>(border_covered) / border : 0.0;
  static const char* kNames[9] = {"top-left", "top", "top-right", "left", "centre", "right",
                                  "bottom-left", "bottom", "bottom-right"};
  for (int i = 0; i < 9; ++i)
    if (regions[i] == 0) c.empty_regions.push_back(kNames[i]);
  return c;
}

Result<IntrinsicsCalibration> CalibrateIntrinsics(const BoardSpec& board, const std::vector<BoardView>& views,
                                                  const IntrinsicsOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(board.Validate());
  if (views.empty()) return InvalidArgumentError("calibrate intrinsics: no images given");
  const std::vector<Eigen::Vector3d> object = board.ObjectPoints();
  IntrinsicsCalibration out;
  out.views.resize(views.size());
  int width = -1, height = -1;
  std::string first_sized;
  std::vector<std::vector<cv::Point3f>> object_points;
  std::vector<std::vector<cv::Point2f>> image_points;
  std::vector<int> used;
  for (size_t i = 0; i < views.size(); ++i) {
    const BoardDetection& d = views[i].detection;
    ViewResult& v = out.views[i];
    v.name = views[i].name;
    v.corners = static_cast<int>(d.ids.size());
    if (!d.found) {
      v.reason = d.reason.empty() ? "no board found" : d.reason;
      continue;
    }
    if (width < 0) {
      width = d.image_width;
      height = d.image_height;
      first_sized = v.name;
    } else if (d.image_width != width || d.image_height != height) {
      v.reason = fmt::format("the image is {}x{} but {} is {}x{}; all views must come from one camera at one resolution",
                             d.image_width, d.image_height, first_sized, width, height);
      continue;
    }
    if (d.ids.size() < 4 || d.ids.size() != d.corners_px.size()) {
      v.reason = fmt::format("{} corners, fewer than the 4 a board pose needs", d.ids.size());
      continue;
    }
    std::vector<cv::Point3f> op;
    std::vector<cv::Point2f> ip;
    for (size_t k = 0; k < d.ids.size(); ++k) {
      if (d.ids[k] < 0 || d.ids[k] >= static_cast<int>(object.size()))
        return InvalidArgumentError(fmt::format("{}: corner id {} is outside board {} (0 … {})", v.name, d.ids[k],
                                                board.ToString(), object.size() - 1));
      const Eigen::Vector3d& p = object[d.ids[k]];
      op.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), 0.0f);
      ip.emplace_back(static_cast<float>(d.corners_px[k].x()), static_cast<float>(d.corners_px[k].y()));
    }
    object_points.push_back(std::move(op));
    image_points.push_back(std::move(ip));
    used.push_back(static_cast<int>(i));
  }
  const int n_used = static_cast<int>(used.size());
  if (n_used < options.min_views) {
    return InvalidArgumentError(fmt::format(
        "calibrate intrinsics: too few views: the board {} was found in {} of {} images, at least {} are needed; take "
        "more views with the whole board visible, tilted differently and spread over the image{}{}",
        board.ToString(), n_used, views.size(), std::max(3, options.min_views), n_used < static_cast<int>(views.size()) ? ". Rejected: " : "",
        RejectedList(out.views)));
  }
  const cv::Size size(width, height);

  // Degenerate motion: parallel board planes (pure translation, rotation about the optical axis,
  // or the same pose again) leave the focal length unobservable.
  double f_guess = std::max(width, height);
  try {
    const cv::Mat k0 = cv::initCameraMatrix2D(object_points, image_points, size, 1.0);
    const double f0 = k0.at<double>(0, 0);
    if (std::isfinite(f0) && f0 > 0.1 * f_guess && f0 < 10 * f_guess) f_guess = f0;
  } catch (const cv::Exception&) {
    // keep the guess: only the normals' spread is needed
  }
  std::vector<Eigen::Vector3d> normals;
  for (int u = 0; u < n_used; ++u) {
    std::vector<cv::Point2f> plane;
    for (const cv::Point3f& p : object_points[u]) plane.emplace_back(p.x, p.y);
    const cv::Mat h = cv::findHomography(plane, image_points[u], 0);
    if (h.empty()) {
      ViewResult& v = out.views[used[u]];
      return InvalidArgumentError(fmt::format("calibrate intrinsics: {}: no homography fits its {} corners (are they "
                                              "collinear?)", v.name, v.corners));
    }
    normals.push_back(NormalFromHomography(h, f_guess, 0.5 * (width - 1), 0.5 * (height - 1)));
  }
  const double spread_guess = LargestAngleDeg(normals);
  if (spread_guess < options.min_tilt_spread_deg) {
    return InvalidArgumentError(fmt::format(
        "calibrate intrinsics: degenerate motion: the board has the same orientation in all {} views (board normals "
        "within {:.2f} deg of each other, at least {:.1f} deg needed), so the focal length cannot be separated from the "
        "distance; tilt the board 20-45 deg about its horizontal and vertical axes between views (moving or rolling it "
        "in its own plane is not enough)",
        n_used, spread_guess, options.min_tilt_spread_deg));
  }

  int flags = 0;
  if (options.fix_aspect_ratio) flags |= cv::CALIB_FIX_ASPECT_RATIO;
  if (options.zero_tangent) flags |= cv::CALIB_ZERO_TANGENT_DIST;
  if (options.fix_k3) flags |= cv::CALIB_FIX_K3;
  cv::Mat k = cv::Mat::eye(3, 3, CV_64F), dist = cv::Mat::zeros(5, 1, CV_64F);
  std::vector<cv::Mat> rvecs, tvecs;
  cv::Mat std_intrinsics, std_extrinsics, per_view;
  double rms = 0;
  try {
    rms = cv::calibrateCamera(object_points, image_points, size, k, dist, rvecs, tvecs, std_intrinsics, std_extrinsics,
                              per_view, flags,
                              cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, DBL_EPSILON));
  } catch (const cv::Exception& e) {
    return InvalidArgumentError(fmt::format("calibrate intrinsics: cv::calibrateCamera failed on {} views: {}", n_used,
                                            e.what()));
  }
  const double fx = k.at<double>(0, 0), fy = k.at<double>(1, 1);
  if (!std::isfinite(rms) || !(fx > 0) || !(fy > 0) || !cv::checkRange(dist))
    return InvalidArgumentError(fmt::format("calibrate intrinsics: the solve diverged (rms {}, fx {}, fy {}); take more "
                                            "views with stronger tilts",
                                            rms, fx, fy));
  out.camera = CameraModel::Pinhole(
      width, height, fx, fy, k.at<double>(0, 2), k.at<double>(1, 2),
      Distortion::BrownConrady(dist.at<double>(0), dist.at<double>(1), dist.at<double>(2), dist.at<double>(3),
                               dist.at<double>(4)));
  out.rms_px = rms;
  out.views_used = n_used;
  out.views_rejected = static_cast<int>(views.size()) - n_used;
  std::vector<Eigen::Vector3d> solved_normals;
  for (int u = 0; u < n_used; ++u) {
    ViewResult& v = out.views[used[u]];
    v.used = true;
    v.rms_px = per_view.at<double>(u);
    cv::Mat r;
    cv::Rodrigues(rvecs[u], r);
    Transform t = Transform::Identity();
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) t.linear()(a, b) = r.at<double>(a, b);
      t.translation()(a) = tvecs[u].at<double>(a);
    }
    v.camera_T_board = t;
    std::vector<cv::Point2f> projected;
    cv::projectPoints(object_points[u], rvecs[u], tvecs[u], k, dist, projected);
    for (size_t c = 0; c < projected.size(); ++c)
      v.max_residual_px = std::max(v.max_residual_px, static_cast<double>(cv::norm(projected[c] - image_points[u][c])));
    solved_normals.push_back(t.linear().col(2));
  }
  out.tilt_spread_deg = LargestAngleDeg(solved_normals);
  if (std_intrinsics.total() >= 9) {
    out.fx_std_px = std_intrinsics.at<double>(0);
    out.fy_std_px = std_intrinsics.at<double>(1);
    out.cx_std_px = std_intrinsics.at<double>(2);
    out.cy_std_px = std_intrinsics.at<double>(3);
    for (int i = 0; i < 5; ++i) out.dist_std[i] = std_intrinsics.at<double>(4 + i);
  }
  out.coverage = ComputeCoverage(views, width, height, options.coverage_cols, options.coverage_rows);
  return out;
}

std::string IntrinsicsToOpenCvYaml(const IntrinsicsCalibration& c, const BoardSpec& board) {
  cv::FileStorage fs(".yaml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
  fs << "image_width" << c.camera.width;
  fs << "image_height" << c.camera.height;
  fs << "board" << board.ToString();
  fs << "square_size" << board.square_m;
  fs << "nframes" << c.views_used;
  const cv::Mat k = (cv::Mat_<double>(3, 3) << c.camera.fx, 0, c.camera.cx, 0, c.camera.fy, c.camera.cy, 0, 0, 1);
  fs << "camera_matrix" << k;
  cv::Mat d(5, 1, CV_64F);
  for (int i = 0; i < 5; ++i) d.at<double>(i) = c.camera.distortion.k[i];
  fs << "distortion_coefficients" << d;
  fs << "avg_reprojection_error" << c.rms_px;
  cv::Mat per_view(std::max(1, c.views_used), 1, CV_64F, cv::Scalar(0));
  fs << "views" << "[";
  int u = 0;
  for (const ViewResult& v : c.views) {
    if (!v.used) continue;
    fs << v.name;
    per_view.at<double>(u++) = v.rms_px;
  }
  fs << "]";
  fs << "per_view_reprojection_errors" << per_view;
  return fs.releaseAndGetString();
}

Status SaveOpenCvIntrinsics(const IntrinsicsCalibration& calibration, const BoardSpec& board, const std::string& path) {
  return WriteFileAtomically(path, IntrinsicsToOpenCvYaml(calibration, board));
}

}  // namespace holocap::calib
