#include "reference/detail_layer_reference.h"

#include <algorithm>
#include <cmath>

namespace holocap::reference {
namespace {

Eigen::Vector3d Unproject(const RefDetailCamera& c, double u, double v, double z) {
  return {(u - c.cx) * z / c.fx, (v - c.cy) * z / c.fy, z};
}

// Σ w_k T_k⁻¹(u) / Σ w_k, T_k(x) = R_k (x − g_k) + g_k + t_k.
Eigen::Vector3d InverseBlend(const fusion::DeformationGraph& g, const fusion::WarpField& w,
                             const std::array<int, 4>& ids, const std::array<double, 4>& ws, const Eigen::Vector3d& u) {
  Eigen::Vector3d acc = Eigen::Vector3d::Zero();
  double total = 0;
  for (int s = 0; s < 4; ++s) {
    if (ids[s] < 0 || !(ws[s] > 0)) continue;
    const Eigen::Matrix3d r = w.node_rotations[ids[s]].cast<double>();
    const Eigen::Vector3d gk = g.node_positions[ids[s]].cast<double>();
    acc += ws[s] * (r.transpose() * (u - gk - w.node_translations[ids[s]].cast<double>()) + gk);
    total += ws[s];
  }
  return total > 0 ? Eigen::Vector3d(acc / total) : u;
}

Eigen::Vector3d ForwardBlend(const fusion::DeformationGraph& g, const fusion::WarpField& w,
                             const std::array<int, 4>& ids, const std::array<double, 4>& ws, const Eigen::Vector3d& v) {
  Eigen::Vector3d acc = Eigen::Vector3d::Zero();
  double total = 0;
  for (int s = 0; s < 4; ++s) {
    if (ids[s] < 0 || !(ws[s] > 0)) continue;
    const Eigen::Vector3d gk = g.node_positions[ids[s]].cast<double>();
    acc += ws[s] * (w.node_rotations[ids[s]].cast<double>() * (v - gk) + gk + w.node_translations[ids[s]].cast<double>());
    total += ws[s];
  }
  return total > 0 ? Eigen::Vector3d(acc / total) : v;
}

// The previous layer at camera point q: bilinear over pixels, linear along rays.
Eigen::Vector2d SamplePrevious(const RefDetailCamera& c, const RefDetailLayer& prev, const Eigen::Vector3d& q,
                               const fusion::DetailLayerOptions& o) {
  if (!(q.z() > 0)) return Eigen::Vector2d::Zero();
  const int S = o.samples;
  const double u = c.fx * q.x() / q.z() + c.cx, v = c.fy * q.y() / q.z() + c.cy;
  const int x0 = static_cast<int>(std::floor(u)), y0 = static_cast<int>(std::floor(v));
  const double ax = u - x0, ay = v - y0, centre = 0.5 * (S - 1);
  double swt = 0, sw = 0, sb = 0;
  for (int dy = 0; dy <= 1; ++dy)
    for (int dx = 0; dx <= 1; ++dx) {
      const int x = x0 + dx, y = y0 + dy;
      if (x < 0 || y < 0 || x >= c.width || y >= c.height) continue;
      const int pix = y * c.width + x;
      if (!(prev.dbar[pix] > 0)) continue;
      const double b = (dx ? ax : 1 - ax) * (dy ? ay : 1 - ay);
      const double f = (q.z() - prev.dbar[pix]) / o.spacing_m + centre;
      if (!(f >= 0 && f <= S - 1)) continue;
      const int i0 = std::min(static_cast<int>(std::floor(f)), S - 2);
      const double a = f - i0;
      const Eigen::Vector2d s0 = prev.samples[static_cast<size_t>(pix) * S + i0];
      const Eigen::Vector2d s1 = prev.samples[static_cast<size_t>(pix) * S + i0 + 1];
      Eigen::Vector2d tw;
      if (s0.y() > 0 && s1.y() > 0) tw = s0 + a * (s1 - s0);
      else if (a < 0.5 ? s0.y() > 0 : s1.y() > 0) tw = a < 0.5 ? s0 : s1;
      else continue;
      swt += b * tw.y() * tw.x();
      sw += b * tw.y();
      sb += b;
    }
  if (!(sw > 0)) return Eigen::Vector2d::Zero();
  return {swt / sw, sw / sb};
}

}  // namespace

RefDetailLayer RefDetailUpdate(const RefDetailCamera& cam, const std::vector<double>& dbar,
                               const std::vector<float>& depth, const std::vector<Eigen::Vector3f>& normal,
                               const RefDetailLayer* previous, const RefDetailMotion* motion,
                               const fusion::DetailLayerOptions& o) {
  const int S = o.samples;
  const size_t n = static_cast<size_t>(cam.width) * cam.height;
  RefDetailLayer out;
  out.dbar = dbar;
  out.samples.assign(n * S, Eigen::Vector2d::Zero());
  const double centre = 0.5 * (S - 1), half_range = centre * o.spacing_m;
  const Eigen::Isometry3d depth_T_world = cam.world_T_depth.inverse();
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const size_t pix = static_cast<size_t>(y) * cam.width + x;
      if (!(dbar[pix] > 0)) continue;
      const bool skinned = motion && motion->pixel_nodes[pix][0] >= 0;
      const bool resample = previous && skinned;
      Eigen::Vector3d q0 = Eigen::Vector3d::Zero(), q1 = Eigen::Vector3d::Zero();
      if (resample) {
        auto back = [&](double z) {
          const Eigen::Vector3d yw = cam.world_T_depth * Unproject(cam, x, y, z);
          const Eigen::Vector3d k = InverseBlend(*motion->graph, *motion->current, motion->pixel_nodes[pix],
                                                 motion->pixel_weights[pix], motion->current->global.inverse() * yw);
          const Eigen::Vector3d xw = motion->previous->global *
                                     ForwardBlend(*motion->graph, *motion->previous, motion->pixel_nodes[pix],
                                                  motion->pixel_weights[pix], k);
          return Eigen::Vector3d(depth_T_world * xw);
        };
        q0 = back(dbar[pix] - half_range);
        q1 = back(dbar[pix] + half_range);
      }
      const double d = depth[pix];
      double w_obs = 0;
      if (d > 0 && std::abs(d - dbar[pix]) <= half_range && (skinned || !motion) && normal[pix].squaredNorm() > 0) {
        const double incidence = -normal[pix].cast<double>().dot(Unproject(cam, x, y, 1.0).normalized());
        if (incidence >= o.min_incidence) w_obs = incidence;
      }
      for (int j = 0; j < S; ++j) {
        Eigen::Vector2d tw = Eigen::Vector2d::Zero();
        if (resample) tw = SamplePrevious(cam, *previous, q0 + (q1 - q0) * (static_cast<double>(j) / (S - 1)), o);
        if (w_obs > 0) {
          const double sdf = d - (dbar[pix] + (j - centre) * o.spacing_m);
          if (sdf >= -o.truncation_m) {
            const double t_obs = std::min(1.0, sdf / o.truncation_m);
            const double total = tw.y() + w_obs;
            tw.x() = (tw.x() * tw.y() + t_obs * w_obs) / total;
            tw.y() = std::min<double>(total, o.max_weight);
          }
        }
        out.samples[pix * S + j] = tw;
      }
    }
  return out;
}

std::vector<double> RefDetailExtract(const RefDetailLayer& layer, const fusion::DetailLayerOptions& o) {
  const int S = o.samples;
  const double centre = 0.5 * (S - 1);
  std::vector<double> out(layer.dbar.size(), 0.0);
  for (size_t pix = 0; pix < layer.dbar.size(); ++pix) {
    if (!(layer.dbar[pix] > 0)) continue;
    for (int j = 0; j + 1 < S; ++j) {
      const Eigen::Vector2d a = layer.samples[pix * S + j], b = layer.samples[pix * S + j + 1];
      if (!(a.y() >= o.min_weight && b.y() >= o.min_weight)) continue;
      if (a.x() > 0 && b.x() <= 0) {
        out[pix] = layer.dbar[pix] + (j - centre + a.x() / (a.x() - b.x())) * o.spacing_m;
        break;
      }
    }
  }
  return out;
}

std::vector<std::optional<double>> RefDetailOffsets(const std::vector<Eigen::Vector3d>& vertices,
                                                    const std::vector<Eigen::Vector3d>& normals,
                                                    const std::vector<RefDetailView>& views,
                                                    const fusion::DetailLayerOptions& o) {
  std::vector<double> swh(vertices.size(), 0.0), sw(vertices.size(), 0.0);
  for (const RefDetailView& view : views) {
    const RefDetailCamera& c = view.camera;
    const Eigen::Isometry3d depth_T_world = c.world_T_depth.inverse();
    const int r = o.edge_radius_px;
    for (size_t i = 0; i < vertices.size(); ++i) {
      const Eigen::Vector3d pc = depth_T_world * vertices[i];
      if (!(pc.z() > 0)) continue;
      const Eigen::Vector3d nc = depth_T_world.linear() * normals[i];
      const double ndot = -nc.dot(pc.normalized());
      if (!(ndot >= o.min_normal_dot)) continue;
      const double u = c.fx * pc.x() / pc.z() + c.cx, v = c.fy * pc.y() / pc.z() + c.cy;
      const int ui = static_cast<int>(std::floor(u + 0.5)), vi = static_cast<int>(std::floor(v + 0.5));
      if (ui - r < 0 || vi - r < 0 || ui + r >= c.width || vi + r >= c.height) continue;
      const double zc = view.coarse[static_cast<size_t>(vi) * c.width + ui];
      if (!(zc > 0) || !(std::abs(zc - pc.z()) <= o.visibility_m)) continue;
      bool edge = false;
      for (int dy = -r; dy <= r && !edge; ++dy)
        for (int dx = -r; dx <= r && !edge; ++dx) {
          const double zn = view.coarse[static_cast<size_t>(vi + dy) * c.width + ui + dx];
          edge = !(zn > 0) || !(std::abs(zn - zc) <= o.edge_step_m);
        }
      if (edge) continue;
      const int x0 = static_cast<int>(std::floor(u)), y0 = static_cast<int>(std::floor(v));
      if (x0 < 0 || y0 < 0 || x0 + 1 >= c.width || y0 + 1 >= c.height) continue;
      const double ax = u - x0, ay = v - y0;
      auto z = [&](int dx, int dy) { return view.detail[static_cast<size_t>(y0 + dy) * c.width + x0 + dx]; };
      if (!(z(0, 0) > 0 && z(1, 0) > 0 && z(0, 1) > 0 && z(1, 1) > 0)) continue;
      const double zs = (1 - ay) * ((1 - ax) * z(0, 0) + ax * z(1, 0)) + ay * ((1 - ax) * z(0, 1) + ax * z(1, 1));
      const double h = (pc * (zs / pc.z()) - pc).dot(nc);
      if (!(std::abs(h) <= o.max_offset_m)) continue;
      const double w = std::pow(ndot, o.normal_exponent);
      swh[i] += w * h;
      sw[i] += w;
    }
  }
  std::vector<std::optional<double>> out(vertices.size());
  for (size_t i = 0; i < vertices.size(); ++i)
    if (sw[i] > 0) out[i] = swh[i] / sw[i];
  return out;
}

}  // namespace holocap::reference
