#include "reference/warp_volume_reference.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

namespace holocap::reference {
namespace {

// Nearest pixel of a projected coordinate, and whether it sits within 1e-3 px of a rounding border.
int RoundPixel(double x, bool* ambiguous) {
  const double f = x + 0.5 - std::floor(x + 0.5);
  if (f < 1e-3 || f > 1 - 1e-3) *ambiguous = true;
  return static_cast<int>(std::floor(x + 0.5));
}

Eigen::Vector3d V3(const cl::Float4& f) { return {f.x, f.y, f.z}; }

// The ≤ 4 nearest points of `candidates` to x within radius (ties by index), Gaussian weights.
template <class GetPoint>
void NearestFour(int count, GetPoint point, const Eigen::Vector3d& x, double radius, double sigma,
                 std::array<int, 4>* ids, std::array<double, 4>* w, bool* ambiguous) {
  std::vector<std::pair<double, int>> d;
  const double r2 = radius * radius;
  for (int k = 0; k < count; ++k) {
    const double d2 = (point(k) - x).squaredNorm();
    if (std::abs(d2 - r2) < 1e-7) *ambiguous = true;
    if (d2 <= r2) d.push_back({d2, k});
  }
  std::sort(d.begin(), d.end());
  if (d.size() > 4 && d[4].first - d[3].first < 1e-9) *ambiguous = true;
  ids->fill(-1);
  w->fill(0);
  double total = 0;
  for (size_t s = 0; s < std::min<size_t>(4, d.size()); ++s) {
    (*ids)[s] = d[s].second;
    (*w)[s] = std::exp(-d[s].first / (2 * sigma * sigma));
    total += (*w)[s];
  }
  if (total > 0)
    for (double& v : *w) v /= total;
}

}  // namespace

RefSkin SkinEuclidean(const std::vector<Eigen::Vector3d>& nodes, const Eigen::Vector3d& x, double radius,
                      double sigma) {
  RefSkin s;
  NearestFour(static_cast<int>(nodes.size()), [&](int k) { return nodes[k]; }, x, radius, sigma, &s.ids, &s.w,
              &s.ambiguous);
  return s;
}

Eigen::Vector3d WarpSkinned(const fusion::DeformationGraph& graph, const fusion::WarpField& warp, const RefSkin& skin,
                            const Eigen::Vector3d& x) {
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  for (int s = 0; s < 4; ++s) {
    const int k = skin.ids[s];
    if (k < 0) continue;
    const Eigen::Vector3d g = graph.node_positions[k].cast<double>();
    p += skin.w[s] * (warp.node_rotations[k].cast<double>() * (x - g) + g + warp.node_translations[k].cast<double>());
  }
  return warp.global * p;
}

Eigen::Vector3d RotateSkinned(const fusion::WarpField& warp, const RefSkin& skin, const Eigen::Vector3d& n) {
  Eigen::Vector3d r = Eigen::Vector3d::Zero();
  for (int s = 0; s < 4; ++s)
    if (skin.ids[s] >= 0) r += skin.w[s] * (warp.node_rotations[skin.ids[s]].cast<double>() * n);
  return (warp.global.linear() * r).normalized();
}

double VertexResidual(const std::vector<RefView>& views, const Eigen::Vector3d& v, const Eigen::Vector3d& n, double mu,
                      double normal_min, bool* ambiguous) {
  double best = 2.0;
  for (const RefView& view : views) {
    const Eigen::Isometry3d dw = view.world_T_depth.inverse();
    const Eigen::Vector3d pc = dw * v;
    if (!(pc.z() > 0)) continue;
    bool amb = false;
    const int u = RoundPixel(view.fx * pc.x() / pc.z() + view.cx, &amb);
    const int w = RoundPixel(view.fy * pc.y() / pc.z() + view.cy, &amb);
    if (u < 0 || w < 0 || u >= view.width || w >= view.height) continue;
    const size_t pix = static_cast<size_t>(w) * view.width + u;
    const double d = view.depth[pix];
    const Eigen::Vector3d nd = view.normal[pix].cast<double>();
    if (!(d > 0) || nd.isZero()) continue;
    const Eigen::Vector3d nc = dw.linear() * n;
    const double facing = nc.dot(pc);
    if (std::abs(facing) < 1e-6 * pc.norm()) amb = true;
    if (!(facing < 0)) {
      *ambiguous |= amb;
      continue;
    }
    if (std::abs(d - (pc.z() - mu)) < 1e-5) amb = true;
    if (d < pc.z() - mu) {
      *ambiguous |= amb;
      continue;
    }
    double r = 1.0;
    if (std::abs(d - (pc.z() + mu)) < 1e-5) amb = true;
    if (d <= pc.z() + mu) {
      if (std::abs(nd.dot(nc) - normal_min) < 1e-5) amb = true;
      if (nd.dot(nc) > normal_min) {
        const Eigen::Vector3d p((u - view.cx) * d / view.fx, (w - view.cy) * d / view.fy, d);
        r = std::min(1.0, std::abs(nd.dot(p - pc)) / mu);
      }
    }
    *ambiguous |= amb;
    best = std::min(best, r);
  }
  return best;
}

std::vector<RefPixelSkin> SkinPixels(const RefView& view, const std::vector<Eigen::Vector3d>& warped_vertices,
                                     const std::vector<Eigen::Vector3d>& warped_normals,
                                     const std::vector<std::array<int32_t, 4>>& vertex_nodes,
                                     const std::vector<std::array<float, 4>>& vertex_weights,
                                     const std::vector<Eigen::Vector3d>& warped_nodes, int splat_px, double assoc_m,
                                     double radius, double sigma) {
  const size_t n = static_cast<size_t>(view.width) * view.height;
  std::vector<double> z1(n, std::numeric_limits<double>::infinity()), z2(n, std::numeric_limits<double>::infinity());
  std::vector<int> idx(n, -1);
  std::vector<char> amb(n, 0);
  const Eigen::Isometry3d dw = view.world_T_depth.inverse();
  for (size_t i = 0; i < warped_vertices.size(); ++i) {
    const Eigen::Vector3d pc = dw * warped_vertices[i];
    if (!(pc.z() > 0)) continue;
    const Eigen::Vector3d nc = dw.linear() * warped_normals[i];
    if (!(nc.dot(pc) < 0)) continue;
    bool edge = false;
    const int u = RoundPixel(view.fx * pc.x() / pc.z() + view.cx, &edge);
    const int w = RoundPixel(view.fy * pc.y() / pc.z() + view.cy, &edge);
    const int reach = splat_px + (edge ? 1 : 0);
    for (int dy = -reach; dy <= reach; ++dy)
      for (int dx = -reach; dx <= reach; ++dx) {
        const int x = u + dx, y = w + dy;
        if (x < 0 || y < 0 || x >= view.width || y >= view.height) continue;
        const size_t pix = static_cast<size_t>(y) * view.width + x;
        if (std::abs(dx) > splat_px || std::abs(dy) > splat_px || edge) {
          amb[pix] = 1;  // the footprint border depends on float rounding
          if (std::abs(dx) > splat_px || std::abs(dy) > splat_px) continue;
        }
        if (pc.z() < z1[pix]) {
          z2[pix] = z1[pix];
          z1[pix] = pc.z();
          idx[pix] = static_cast<int>(i);
        } else if (pc.z() < z2[pix]) {
          z2[pix] = pc.z();
        }
      }
  }
  std::vector<RefPixelSkin> out(n);
  const Eigen::Isometry3d& wd = view.world_T_depth;
  for (int y = 0; y < view.height; ++y)
    for (int x = 0; x < view.width; ++x) {
      const size_t pix = static_cast<size_t>(y) * view.width + x;
      RefPixelSkin& s = out[pix];
      s.ambiguous = amb[pix];
      const double d = view.depth[pix];
      if (!(d > 0)) continue;
      if (z2[pix] - z1[pix] < 1e-5) s.ambiguous = true;
      if (idx[pix] >= 0 && std::abs(std::abs(z1[pix] - d) - assoc_m) < 1e-5) s.ambiguous = true;
      if (idx[pix] >= 0 && std::abs(z1[pix] - d) < assoc_m) {
        for (int k = 0; k < 4; ++k) {
          s.ids[k] = vertex_nodes[idx[pix]][k];
          s.w[k] = vertex_weights[idx[pix]][k];
        }
      } else {
        const Eigen::Vector3d p = wd * Eigen::Vector3d((x - view.cx) * d / view.fx, (y - view.cy) * d / view.fy, d);
        NearestFour(static_cast<int>(warped_nodes.size()), [&](int k) { return warped_nodes[k]; }, p, radius, sigma,
                    &s.ids, &s.w, &s.ambiguous);
      }
    }
  return out;
}

void FuseKeyView(const std::vector<cl::Float4>& warped, const std::vector<cl::Float4>& normals,
                 const std::vector<cl_int4>& voxel_nodes, const std::vector<cl::Float4>& voxel_weights,
                 const RefView& view, const std::vector<cl_int4>& pixel_nodes,
                 const std::vector<cl::Float4>& pixel_weights, const FuseRules& rules,
                 std::vector<fusion::Voxel>* voxels, std::vector<char>* ambiguous) {
  const Eigen::Isometry3d dw = view.world_T_depth.inverse();
  const double mu = rules.truncation_m;
  for (size_t i = 0; i < warped.size(); ++i) {
    if (warped[i].w == 0.0f) continue;
    const Eigen::Vector3d pc = dw * V3(warped[i]);
    if (!(pc.z() > 0)) continue;
    bool amb = false;
    const int u = RoundPixel(view.fx * pc.x() / pc.z() + view.cx, &amb);
    const int v = RoundPixel(view.fy * pc.y() / pc.z() + view.cy, &amb);
    if (u < 0 || v < 0 || u >= view.width || v >= view.height) {
      (*ambiguous)[i] |= amb;
      continue;
    }
    const size_t pix = static_cast<size_t>(v) * view.width + u;
    const double d = view.depth[pix];
    if (!(d > 0)) {
      (*ambiguous)[i] |= amb;
      continue;
    }
    const double sdf = d - pc.z();
    if (std::abs(sdf + mu) < 1e-5 || std::abs(sdf - mu) < 1e-5) amb = true;
    if (sdf < -mu) {
      (*ambiguous)[i] |= amb;
      continue;
    }
    // Same-surface score, eq. 10.
    const int va[4] = {voxel_nodes[i].s[0], voxel_nodes[i].s[1], voxel_nodes[i].s[2], voxel_nodes[i].s[3]};
    const double wa[4] = {voxel_weights[i].x, voxel_weights[i].y, voxel_weights[i].z, voxel_weights[i].w};
    const int pb[4] = {pixel_nodes[pix].s[0], pixel_nodes[pix].s[1], pixel_nodes[pix].s[2], pixel_nodes[pix].s[3]};
    const double wb[4] = {pixel_weights[pix].x, pixel_weights[pix].y, pixel_weights[pix].z, pixel_weights[pix].w};
    double score = 0;
    for (int a = 0; a < 4; ++a) {
      if (va[a] < 0) continue;
      for (int b = 0; b < 4; ++b)
        if (pb[b] == va[a]) score += std::min(wa[a], wb[b]);
    }
    if (std::abs(score - rules.same_surface_min) < 1e-4) amb = true;
    if (!(score > rules.same_surface_min)) {
      (*ambiguous)[i] |= amb;
      continue;
    }
    const bool band = sdf <= mu;
    double t = 1.0, w = rules.free_space_weight;
    if (band) {
      t = sdf / mu;
      const Eigen::Vector3d nd = view.normal[pix].cast<double>();
      if (nd.isZero()) {
        (*ambiguous)[i] |= amb;
        continue;
      }
      w = 1.0;
      if (normals[i].w != 0.0f) w = ((dw.linear() * V3(normals[i])).dot(nd) + 0.5) / 1.5;
      w *= (rules.distance_ref_m / d) * (rules.distance_ref_m / d);
    }
    if (std::abs(w) < 1e-5) amb = true;
    (*ambiguous)[i] |= amb;
    if (!(w > 0)) continue;
    fusion::Voxel& vx = (*voxels)[i];
    const double wsum = vx.weight + w;
    if (band && view.has_color && (view.color[pix] >> 24) == 255u) {
      const uint32_t co = view.color[pix];
      if ((vx.color >> 24) == 0u || vx.weight == 0.0f) {
        vx.color = co | (255u << 24);
      } else {
        const double wc = std::min<double>(vx.weight, rules.color_max_weight);
        uint32_t packed = 255u << 24;
        for (int k = 0; k < 3; ++k) {
          const double old_c = (vx.color >> (8 * k)) & 255u, obs_c = (co >> (8 * k)) & 255u;
          const double c = std::clamp(std::floor((old_c * wc + obs_c * w) / (wc + w) + 0.5), 0.0, 255.0);
          packed |= static_cast<uint32_t>(c) << (8 * k);
        }
        vx.color = packed;
      }
    }
    vx.tsdf = static_cast<float>((vx.tsdf * static_cast<double>(vx.weight) + t * w) / wsum);
    vx.weight = static_cast<float>(std::min(wsum, rules.max_weight));
  }
}

std::map<Eigen::Vector3i, RefDataVoxel, Vec3iLess> WarpCubes(const fusion::HostBricks& key,
                                                            const std::vector<cl::Float4>& warped, double voxel_m,
                                                            double edge_min, double edge_max, double weight_scale,
                                                            double max_weight) {
  std::map<Eigen::Vector3i, int, Vec3iLess> slot_of;
  for (size_t b = 0; b < key.coords.size(); ++b) slot_of[key.coords[b]] = static_cast<int>(b);
  auto index_of = [&](const Eigen::Vector3i& g) -> long {
    const Eigen::Vector3i b(g.x() >> 3, g.y() >> 3, g.z() >> 3);
    auto it = slot_of.find(b);
    if (it == slot_of.end()) return -1;
    return static_cast<long>(it->second) * fusion::kBrickVoxels + ((g.z() & 7) * 8 + (g.y() & 7)) * 8 + (g.x() & 7);
  };
  static const int kTets[6][4] = {{0, 1, 3, 7}, {0, 1, 5, 7}, {0, 2, 3, 7}, {0, 2, 6, 7}, {0, 4, 5, 7}, {0, 4, 6, 7}};
  struct Vote {
    double abs_d = std::numeric_limits<double>::infinity(), second = std::numeric_limits<double>::infinity();
    long cube = -1;
    double tsdf = 0, weight = 0;
    bool ambiguous = false;
  };
  std::map<Eigen::Vector3i, Vote, Vec3iLess> votes;
  for (size_t b = 0; b < key.coords.size(); ++b)
    for (int lv = 0; lv < fusion::kBrickVoxels; ++lv) {
      const Eigen::Vector3i g = key.coords[b] * 8 + Eigen::Vector3i(lv & 7, (lv >> 3) & 7, lv >> 6);
      Eigen::Vector3d p[8];
      double t[8], wt[8];
      bool ok = true, band = false;
      for (int c = 0; c < 8 && ok; ++c) {
        const long i = index_of(g + Eigen::Vector3i(c & 1, (c >> 1) & 1, c >> 2));
        if (i < 0 || warped[i].w != 1.0f || !(key.voxels[i].weight > 0)) {
          ok = false;
          break;
        }
        p[c] = V3(warped[i]);
        t[c] = key.voxels[i].tsdf;
        wt[c] = key.voxels[i].weight;
        band |= std::abs(t[c]) < 1.0;
      }
      if (!ok || !band) continue;
      bool cube_amb = false;
      for (int c = 0; c < 8 && ok; ++c)
        for (int a = 0; a < 3; ++a) {
          const int n = c | (1 << a);
          if (n == c) continue;
          const double l = (p[n] - p[c]).norm() / voxel_m;
          if (std::abs(l - edge_min) < 1e-4 || std::abs(l - edge_max) < 1e-4) cube_amb = true;
          if (l < edge_min || l > edge_max) ok = false;
        }
      const double sign[6] = {1, -1, -1, 1, 1, -1};
      for (int k = 0; k < 6 && ok; ++k) {
        const double vol = (p[kTets[k][1]] - p[kTets[k][0]]).cross(p[kTets[k][2]] - p[kTets[k][0]]).dot(
                               p[kTets[k][3]] - p[kTets[k][0]]) * sign[k];
        if (std::abs(vol) < 1e-15) cube_amb = true;
        if (vol <= 0) ok = false;
      }
      if (!ok) continue;
      Eigen::Vector3d lo = p[0], hi = p[0];
      for (int c = 1; c < 8; ++c) {
        lo = lo.cwiseMin(p[c]);
        hi = hi.cwiseMax(p[c]);
      }
      const long cube = static_cast<long>(b) * fusion::kBrickVoxels + lv;
      const Eigen::Vector3i j0 = (lo / voxel_m - Eigen::Vector3d::Constant(0.5)).array().ceil().cast<int>();
      const Eigen::Vector3i j1 = (hi / voxel_m - Eigen::Vector3d::Constant(0.5)).array().floor().cast<int>();
      for (int jz = j0.z() - 1; jz <= j1.z() + 1; ++jz)
        for (int jy = j0.y() - 1; jy <= j1.y() + 1; ++jy)
          for (int jx = j0.x() - 1; jx <= j1.x() + 1; ++jx) {
            const Eigen::Vector3i j(jx, jy, jz);
            const Eigen::Vector3d q = (j.cast<double>() + Eigen::Vector3d::Constant(0.5)) * voxel_m;
            for (int k = 0; k < 6; ++k) {
              const Eigen::Vector3d& a = p[kTets[k][0]];
              Eigen::Matrix3d m;
              m << p[kTets[k][1]] - a, p[kTets[k][2]] - a, p[kTets[k][3]] - a;
              const Eigen::Vector3d bc = m.inverse() * (q - a);
              const double b0 = 1 - bc.sum();
              const double mn = std::min({b0, bc.x(), bc.y(), bc.z()});
              if (mn < -1e-4) continue;
              Vote& v = votes[j];
              if (mn < 1e-4) v.ambiguous = true;  // on the cube's border
              if (cube_amb) v.ambiguous = true;
              const double tsdf = b0 * t[kTets[k][0]] + bc.x() * t[kTets[k][1]] + bc.y() * t[kTets[k][2]] +
                                  bc.z() * t[kTets[k][3]];
              const double w = b0 * wt[kTets[k][0]] + bc.x() * wt[kTets[k][1]] + bc.y() * wt[kTets[k][2]] +
                               bc.z() * wt[kTets[k][3]];
              if (v.cube == cube) break;  // another tetrahedron of the same cube (shared face)
              const double ad = std::abs(tsdf);
              if (ad < v.abs_d) {
                v.second = v.abs_d;
                v.abs_d = ad;
                v.cube = cube;
                v.tsdf = tsdf;
                v.weight = std::min(w * weight_scale, max_weight);
              } else {
                v.second = std::min(v.second, ad);
              }
              break;
            }
          }
    }
  std::map<Eigen::Vector3i, RefDataVoxel, Vec3iLess> out;
  for (const auto& [j, v] : votes) {
    RefDataVoxel r;
    r.tsdf = v.tsdf;
    r.weight = v.weight;
    r.abs_margin = v.second - v.abs_d;
    r.ambiguous = v.ambiguous || r.abs_margin < 1e-4;
    out[j] = r;
  }
  return out;
}

}  // namespace holocap::reference
