#include "core/camera_model.h"

#include <Eigen/Dense>
#include <cmath>
#include <fmt/format.h>

namespace holocap {

bool Distortion::IsNone() const {
  if (model == Model::kNone) return true;
  for (double v : k)
    if (v != 0.0) return false;
  return true;
}

CameraModel CameraModel::Pinhole(int width, int height, double fx, double fy, double cx, double cy,
                                 Distortion distortion) {
  CameraModel c;
  c.width = width;
  c.height = height;
  c.fx = fx;
  c.fy = fy;
  c.cx = cx;
  c.cy = cy;
  c.distortion = distortion;
  return c;
}

Status CameraModel::Validate() const {
  if (width <= 0 || height <= 0)
    return InvalidArgumentError(fmt::format("image size {}x{} must be positive", width, height));
  if (!(fx > 0) || !(fy > 0) || !std::isfinite(fx) || !std::isfinite(fy))
    return InvalidArgumentError(fmt::format("focal lengths fx={} fy={} must be positive and finite", fx, fy));
  if (!std::isfinite(cx) || !std::isfinite(cy))
    return InvalidArgumentError("principal point is not finite");
  for (double v : distortion.k)
    if (!std::isfinite(v)) return InvalidArgumentError("a distortion coefficient is not finite");
  return OkStatus();
}

Eigen::Vector2d CameraModel::Distort(const Eigen::Vector2d& xy) const {
  if (distortion.model == Distortion::Model::kNone) return xy;
  const auto& [k1, k2, p1, p2, k3] = distortion.k;
  const double x = xy.x(), y = xy.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  return {x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
          y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y};
}

Eigen::Vector2d CameraModel::Undistort(const Eigen::Vector2d& xy_distorted) const {
  if (distortion.model == Distortion::Model::kNone) return xy_distorted;
  const auto& [k1, k2, p1, p2, k3] = distortion.k;
  Eigen::Vector2d xy = xy_distorted;  // the usual starting point: distortion is small
  for (int iter = 0; iter < 20; ++iter) {
    const double x = xy.x(), y = xy.y();
    const double r2 = x * x + y * y;
    const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
    const Eigen::Vector2d f = Distort(xy) - xy_distorted;
    Eigen::Matrix2d j;
    j(0, 0) = radial + x * dradial_dr2 * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x;
    j(0, 1) = x * dradial_dr2 * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y;
    j(1, 0) = y * dradial_dr2 * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y;
    j(1, 1) = radial + y * dradial_dr2 * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x;
    const Eigen::Vector2d step = j.partialPivLu().solve(f);
    xy -= step;
    if (step.squaredNorm() < 1e-30) break;
  }
  return xy;
}

Eigen::Vector2d CameraModel::Project(const Eigen::Vector3d& p_cam) const {
  const Eigen::Vector2d d = Distort({p_cam.x() / p_cam.z(), p_cam.y() / p_cam.z()});
  return {fx * d.x() + cx, fy * d.y() + cy};
}

Eigen::Vector3d CameraModel::Unproject(const Eigen::Vector2d& uv_px, double z) const {
  const Eigen::Vector2d xy = Undistort({(uv_px.x() - cx) / fx, (uv_px.y() - cy) / fy});
  return {xy.x() * z, xy.y() * z, z};
}

CameraModel CameraModel::WithoutDistortion() const {
  CameraModel c = *this;
  c.distortion = Distortion::None();
  return c;
}

UndistortMap CameraModel::BuildUndistortMap(const CameraModel& target) const {
  UndistortMap map{Image<float>(target.width, target.height), Image<float>(target.width, target.height)};
  for (int y = 0; y < target.height; ++y) {
    for (int x = 0; x < target.width; ++x) {
      const Eigen::Vector3d ray((x - target.cx) / target.fx, (y - target.cy) / target.fy, 1.0);
      const Eigen::Vector2d uv = Project(ray);
      map.map_x.at(x, y) = static_cast<float>(uv.x());
      map.map_y.at(x, y) = static_cast<float>(uv.y());
    }
  }
  return map;
}

Eigen::Matrix3d CameraModel::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

namespace {
// out(x, y) = in(round(map(x, y))), 0 where the source pixel is outside the image.
template <class T>
Image<T> RemapNearest(const Image<T>& in, const UndistortMap& map) {
  Image<T> out(map.map_x.width(), map.map_x.height());
  for (int y = 0; y < out.height(); ++y) {
    for (int x = 0; x < out.width(); ++x) {
      const int sx = static_cast<int>(std::lround(map.map_x.at(x, y)));
      const int sy = static_cast<int>(std::lround(map.map_y.at(x, y)));
      if (in.InBounds(sx, sy)) out.at(x, y) = in.at(sx, sy);
    }
  }
  return out;
}
}  // namespace

DepthImage RemapDepthNearest(const DepthImage& depth, const UndistortMap& map) {
  return DepthImage{RemapNearest(depth.counts, map), depth.unit_m};
}

Mask RemapMaskNearest(const Mask& mask, const UndistortMap& map) { return RemapNearest(mask, map); }

}  // namespace holocap
