// ExtractDataCloud. See solver/data_cloud.h.
#include "solver/data_cloud.h"

#include <algorithm>

namespace holocap::solver {

DataCloud ExtractDataCloud(std::span<const HostView> views, int stride) {
  stride = std::max(1, stride);
  DataCloud cloud;
  for (int view = 0; view < static_cast<int>(views.size()); ++view) {
    const HostView& hv = views[view];
    const Eigen::Matrix3f rotation = hv.world_T_depth.linear().cast<float>();
    const Eigen::Vector3f translation = hv.world_T_depth.translation().cast<float>();
    const int w = hv.camera.width, h = hv.camera.height;
    if (hv.vertex.size() < static_cast<size_t>(w) * h || hv.normal.size() < static_cast<size_t>(w) * h) continue;
    for (int y = 0; y < h; y += stride)
      for (int x = 0; x < w; x += stride) {
        const size_t pix = static_cast<size_t>(y) * w + x;
        const cl::Float4 v = hv.vertex[pix], n = hv.normal[pix];
        if (!(v.w > 0.0f) || !(n.w > 0.0f)) continue;
        const Eigen::Vector3f p(v.x, v.y, v.z), nn(n.x, n.y, n.z);
        if (!p.allFinite() || !nn.allFinite() || !(nn.squaredNorm() > 0.25f)) continue;
        cloud.points.push_back(rotation * p + translation);
        cloud.normals.push_back((rotation * nn).normalized());
        cloud.views.push_back(view);
      }
  }
  return cloud;
}

}  // namespace holocap::solver
