#include "reference/raycast_reference.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace holocap::reference {
namespace {

int FloorDiv8(int g) { return g >= 0 ? g / 8 : -((-g + 7) / 8); }
int Mod8(int g) { return g - 8 * FloorDiv8(g); }

float BoxExit(const Eigen::Vector3f& o, const Eigen::Vector3f& d, const Eigen::Vector3f& lo,
              const Eigen::Vector3f& hi) {
  float t = std::numeric_limits<float>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (d[a] > 0.0f) t = std::min(t, (hi[a] - o[a]) / d[a]);
    if (d[a] < 0.0f) t = std::min(t, (lo[a] - o[a]) / d[a]);
  }
  return t;
}

}  // namespace

HostTsdf::HostTsdf(const fusion::HostBricks& bricks, float voxel_m, float truncation_m)
    : bricks_(bricks), voxel_m_(voxel_m), truncation_m_(truncation_m) {
  for (size_t i = 0; i < bricks.coords.size(); ++i) index_[fusion::BrickKey(bricks.coords[i])] = static_cast<int>(i);
}

bool HostTsdf::Allocated(const Eigen::Vector3i& brick) const { return index_.count(fusion::BrickKey(brick)) > 0; }

bool HostTsdf::Sample(const Eigen::Vector3f& p, float* tsdf, Eigen::Vector3f* rgb, bool* has_color) const {
  const Eigen::Vector3f q = p / voxel_m_ - Eigen::Vector3f::Constant(0.5f);
  const Eigen::Vector3f fl(std::floor(q.x()), std::floor(q.y()), std::floor(q.z()));
  const Eigen::Vector3f f = q - fl;
  const Eigen::Vector3i g0 = fl.cast<int>();
  float s = 0.0f;
  Eigen::Vector3f c = Eigen::Vector3f::Zero();
  bool all_color = true;
  for (int i = 0; i < 8; ++i) {
    const int dx = i & 1, dy = (i >> 1) & 1, dz = (i >> 2) & 1;
    const Eigen::Vector3i g = g0 + Eigen::Vector3i(dx, dy, dz);
    const Eigen::Vector3i b(FloorDiv8(g.x()), FloorDiv8(g.y()), FloorDiv8(g.z()));
    auto it = index_.find(fusion::BrickKey(b));
    if (it == index_.end()) return false;
    const fusion::Voxel& v =
        bricks_.voxels[static_cast<size_t>(it->second) * fusion::kBrickVoxels +
                       (Mod8(g.z()) * 8 + Mod8(g.y())) * 8 + Mod8(g.x())];
    if (!(v.weight > 0.0f)) return false;
    const float w = ((dx ? f.x() : 1.0f - f.x()) * (dy ? f.y() : 1.0f - f.y())) * (dz ? f.z() : 1.0f - f.z());
    s += w * v.tsdf;
    if ((v.color >> 24) == 0u) all_color = false;
    c += w * Eigen::Vector3f(static_cast<float>(v.color & 255u), static_cast<float>((v.color >> 8) & 255u),
                             static_cast<float>((v.color >> 16) & 255u));
  }
  *tsdf = s;
  if (rgb) *rgb = c;
  if (has_color) *has_color = all_color;
  return true;
}

std::vector<RaycastPixel> Raycast(const HostTsdf& tsdf, const RaycastCamera& cam, const Transform& world_T_camera,
                                  float min_depth_m, float max_depth_m, float max_step_m) {
  std::vector<RaycastPixel> out(static_cast<size_t>(cam.width) * cam.height);
  const float voxel_m = tsdf.voxel_m();
  const float mu = tsdf.truncation_m();
  const float brick_m = voxel_m * 8.0f;
  const Eigen::Matrix3f R = world_T_camera.linear().cast<float>();
  const Eigen::Vector3f o = world_T_camera.translation().cast<float>();
  const int max_steps = static_cast<int>(std::min(1e7, (max_depth_m - min_depth_m) / voxel_m * 2.0 + 64.0));
  for (int y = 0; y < cam.height; ++y) {
    for (int x = 0; x < cam.width; ++x) {
      const Eigen::Vector3f dc((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0f);
      const Eigen::Vector3f dn = dc / dc.norm();
      const Eigen::Vector3f d = R * dn;
      float t = min_depth_m / dn.z();
      const float t_end = max_depth_m / dn.z();
      float prev_sdf = 0.0f, prev_t = 0.0f;
      bool have_prev = false, hit = false;
      float t_hit = 0.0f;
      for (int step = 0; step < max_steps && t < t_end; ++step) {
        const Eigen::Vector3f p = o + t * d;
        const Eigen::Vector3i b(static_cast<int>(std::floor(p.x() / brick_m)),
                                static_cast<int>(std::floor(p.y() / brick_m)),
                                static_cast<int>(std::floor(p.z() / brick_m)));
        if (!tsdf.Allocated(b)) {
          const Eigen::Vector3f lo = b.cast<float>() * brick_m;
          t = std::max(BoxExit(o, d, lo, lo + Eigen::Vector3f::Constant(brick_m)), t) + voxel_m * 1e-3f;
          have_prev = false;
          continue;
        }
        float sdf;
        if (!tsdf.Sample(p, &sdf)) {
          have_prev = false;
          t += voxel_m;
          continue;
        }
        if (have_prev && prev_sdf > 0.0f && sdf < 0.0f) {
          float ta = prev_t, sa = prev_sdf, tb = t, sb = sdf;
          t_hit = ta + (tb - ta) * sa / (sa - sb);
          float sm;
          if (tsdf.Sample(o + t_hit * d, &sm)) {
            if (sm > 0.0f) {
              ta = t_hit;
              sa = sm;
            } else {
              tb = t_hit;
              sb = sm;
            }
            if (sa > 0.0f && sb < 0.0f) t_hit = ta + (tb - ta) * sa / (sa - sb);
          }
          hit = true;
          break;
        }
        if (have_prev && prev_sdf < 0.0f && sdf > 0.0f) break;
        prev_sdf = sdf;
        prev_t = t;
        have_prev = true;
        t += std::clamp(0.8f * sdf * mu, voxel_m, max_step_m);
      }
      if (!hit) continue;
      const Eigen::Vector3f p = o + t_hit * d;
      Eigen::Vector3f g;
      bool ok = true;
      for (int a = 0; a < 3 && ok; ++a) {
        Eigen::Vector3f e = Eigen::Vector3f::Zero();
        e[a] = voxel_m;
        float s0, s1;
        ok = tsdf.Sample(p - e, &s0) && tsdf.Sample(p + e, &s1);
        if (ok) g[a] = s1 - s0;
      }
      if (!ok || !(g.norm() > 0.0f)) continue;
      RaycastPixel& px = out[static_cast<size_t>(y) * cam.width + x];
      px.hit = true;
      px.vertex = t_hit * dn;
      px.normal = R.transpose() * g.normalized();
      float s;
      Eigen::Vector3f rgb;
      bool has_color = false;
      if (tsdf.Sample(p, &s, &rgb, &has_color) && has_color) {
        px.rgb = rgb;
        px.intensity = std::max((0.299f * rgb.x() + 0.587f * rgb.y() + 0.114f * rgb.z()) / 255.0f, 1e-6f);
      }
    }
  }
  return out;
}

}  // namespace holocap::reference
