// The camera model: pinhole plus Brown–Conrady (OpenCV's k1 k2 p1 p2 k3) distortion, in the
// OpenCV camera frame (x right, y down, z forward), pixel centres at integer coordinates.
//
// Example usage:
//   CameraModel cam = CameraModel::Pinhole(640, 576, 504, 504, 320, 288);
//   Eigen::Vector2d uv_px = cam.Project(p_depth);          // distorts when a model is set
//   Eigen::Vector3d p = cam.Unproject(uv_px, p_depth.z());  // p ≈ p_depth
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "core/image.h"
#include "core/status.h"

namespace holocap {

struct Distortion {
  enum class Model { kNone, kBrownConrady };
  Model model = Model::kNone;
  std::array<double, 5> k{};  // k1, k2, p1, p2, k3 (OpenCV order)

  bool IsNone() const;
  static Distortion None() { return {}; }
  static Distortion BrownConrady(double k1, double k2, double p1, double p2, double k3) {
    return {Model::kBrownConrady, {k1, k2, p1, p2, k3}};
  }
};

// Per-pixel lookup for undistortion: target pixel (x, y) samples the source image at
// (map_x(x, y), map_y(x, y)). The layout of cv::initUndistortRectifyMap's CV_32FC1 pair.
struct UndistortMap {
  Image<float> map_x;
  Image<float> map_y;
};

class CameraModel {
 public:
  CameraModel() = default;
  static CameraModel Pinhole(int width, int height, double fx, double fy, double cx, double cy,
                             Distortion distortion = {});

  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  Distortion distortion;

  // kInvalidArgument when sizes or focal lengths are not positive or a value is not finite.
  Status Validate() const;

  // Normalised image coordinates (x/z, y/z) → distorted normalised coordinates.
  Eigen::Vector2d Distort(const Eigen::Vector2d& xy) const;
  // The inverse of Distort by Gauss–Newton; |Distort(Undistort(d)) − d| < 1e-10 inside the
  // image for realistic lenses.
  Eigen::Vector2d Undistort(const Eigen::Vector2d& xy_distorted) const;

  // Camera-frame point (z > 0) → pixel, distortion applied.
  Eigen::Vector2d Project(const Eigen::Vector3d& p_cam) const;
  // Pixel plus depth along z (metres) → camera-frame point, distortion removed.
  Eigen::Vector3d Unproject(const Eigen::Vector2d& uv_px, double z) const;

  bool InImage(const Eigen::Vector2d& uv_px) const {
    return uv_px.x() >= -0.5 && uv_px.y() >= -0.5 && uv_px.x() < width - 0.5 && uv_px.y() < height - 0.5;
  }

  // The same intrinsics without distortion.
  CameraModel WithoutDistortion() const;

  // Map from the undistorted image seen by `target` (a pinhole camera; its distortion is ignored)
  // to this camera's distorted pixels. `target` defaults to WithoutDistortion().
  UndistortMap BuildUndistortMap(const CameraModel& target) const;
  UndistortMap BuildUndistortMap() const { return BuildUndistortMap(WithoutDistortion()); }

  // 3×3 intrinsic matrix.
  Eigen::Matrix3d K() const;
};

// Nearest-neighbour remap of depth through `map` (depth must never be interpolated across edges).
DepthImage RemapDepthNearest(const DepthImage& depth, const UndistortMap& map);
// The same lookup for a foreground mask (pixels mapped from outside the image are background).
Mask RemapMaskNearest(const Mask& mask, const UndistortMap& map);

}  // namespace holocap
