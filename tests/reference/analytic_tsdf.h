// Test scenes as signed distance functions, sampled straight into TsdfVolume bricks (HostBricks for
// TsdfVolume::Upload), so raycasting and tracking are tested without the integration stage. Also
// the exact ray intersection of the same scenes by sphere tracing in double precision.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>

#include "fusion/tsdf_volume.h"

namespace holocap::reference {

// Signed distance in metres (positive outside / in free space) and an RGB colour 0..255.
using SdfFn = std::function<double(const Eigen::Vector3d&)>;
using ColorFn = std::function<Eigen::Vector3d(const Eigen::Vector3d&)>;

inline uint32_t PackRgb(const Eigen::Vector3d& c) {
  auto q = [](double v) { return static_cast<uint32_t>(std::clamp(v + 0.5, 0.0, 255.0)); };
  return q(c.x()) | (q(c.y()) << 8) | (q(c.z()) << 16) | (255u << 24);
}

// Every brick inside [lo, hi] whose centre lies within μ + half the brick diagonal of the surface;
// each voxel gets tsdf = clamp(sdf/μ, −1, 1), weight 1 and the colour at its centre.
inline fusion::HostBricks SampleSdf(const SdfFn& sdf, const ColorFn& color, const Eigen::Vector3d& lo,
                                    const Eigen::Vector3d& hi, double voxel_m, double truncation_m) {
  fusion::HostBricks out;
  const double brick_m = voxel_m * fusion::kBrickSize;
  const double reach = truncation_m + 0.5 * std::sqrt(3.0) * brick_m;
  const Eigen::Vector3i b0 = (lo / brick_m).array().floor().cast<int>();
  const Eigen::Vector3i b1 = (hi / brick_m).array().floor().cast<int>();
  for (int bz = b0.z(); bz <= b1.z(); ++bz)
    for (int by = b0.y(); by <= b1.y(); ++by)
      for (int bx = b0.x(); bx <= b1.x(); ++bx) {
        const Eigen::Vector3d centre = (Eigen::Vector3d(bx, by, bz) + Eigen::Vector3d::Constant(0.5)) * brick_m;
        if (std::abs(sdf(centre)) > reach) continue;
        out.coords.push_back({bx, by, bz});
        for (int z = 0; z < 8; ++z)
          for (int y = 0; y < 8; ++y)
            for (int x = 0; x < 8; ++x) {
              const Eigen::Vector3d p = (Eigen::Vector3d(bx * 8 + x, by * 8 + y, bz * 8 + z) +
                                         Eigen::Vector3d::Constant(0.5)) * voxel_m;
              const double s = std::clamp(sdf(p) / truncation_m, -1.0, 1.0);
              out.voxels.push_back({static_cast<float>(s), 1.0f, PackRgb(color(p))});
            }
      }
  return out;
}

inline double SphereSdf(const Eigen::Vector3d& p, const Eigen::Vector3d& c, double r) { return (p - c).norm() - r; }

// Nearest t > t_min with o + t·d on the sphere, or +inf (d unit).
inline double IntersectSphere(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector3d& c, double r,
                              double t_min = 0.0) {
  const Eigen::Vector3d oc = o - c;
  const double b = oc.dot(d);
  const double disc = b * b - (oc.squaredNorm() - r * r);
  if (disc < 0) return std::numeric_limits<double>::infinity();
  const double s = std::sqrt(disc);
  if (-b - s > t_min) return -b - s;
  return std::numeric_limits<double>::infinity();
}

}  // namespace holocap::reference
