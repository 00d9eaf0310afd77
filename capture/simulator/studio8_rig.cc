#include "capture/simulator/studio8_rig.h"

#include <cmath>
#include <string>

namespace holocap::capture {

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

calib::Rig MakeStudio8Rig(Studio8Size size) {
  constexpr double kRadius = 2.0;
  constexpr double kHeights[8] = {0.9, 2.0, 1.3, 1.7, 0.9, 2.0, 1.3, 1.7};
  const double f = size == Studio8Size::kFull ? 1.0 : 0.5;
  calib::Rig rig;
  for (int k = 0; k < 8; ++k) {
    calib::Sensor s;
    s.id = "bar" + std::to_string(k);
    s.serial = "SIM-000" + std::to_string(k);
    s.depth = CameraModel::Pinhole(static_cast<int>(640 * f), static_cast<int>(576 * f), 504 * f, 504 * f, 320 * f, 288 * f);
    s.depth_unit_m = 0.001;
    s.min_depth_m = 0.25;
    s.max_depth_m = 5.0;
    s.color = CameraModel::Pinhole(static_cast<int>(1280 * f), static_cast<int>(720 * f), 605 * f, 605 * f, 640 * f, 360 * f);  // ~ Azure Kinect 720p: 90° x 59° FOV
    s.color_T_depth = Transform::Identity();
    s.color_T_depth.translation() = Eigen::Vector3d(0.032, 0, 0);
    const double a = k * M_PI / 4.0;
    s.world_T_depth = LookAt({kRadius * std::sin(a), kHeights[k], kRadius * std::cos(a)}, {0, 1, 0});
    s.time_offset_ns = 0;
    rig.sensors.push_back(s);
  }
  return rig;
}

}  // namespace holocap::capture
