#include "reference/depth_to_vertex.h"

namespace holocap::reference {

void DepthToVertex(const DepthImage& depth, const PinholeK& k, double min_m, double max_m,
                   std::vector<Eigen::Vector3d>* points, std::vector<bool>* valid) {
  const int w = depth.width(), h = depth.height();
  points->assign(static_cast<size_t>(w) * h, Eigen::Vector3d::Zero());
  valid->assign(static_cast<size_t>(w) * h, false);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const size_t i = static_cast<size_t>(v) * w + u;
      const uint16_t c = depth.counts.at(u, v);
      const double z = c * depth.unit_m;
      if (c == 0 || z < min_m || z > max_m) continue;
      (*points)[i] = Eigen::Vector3d((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
      (*valid)[i] = true;
    }
  }
}

}  // namespace holocap::reference
