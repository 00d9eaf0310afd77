// Reference of atlas/kernels/bake_atlas.cl; see atlas_reference.h.
#include "reference/atlas_reference.h"

#include <algorithm>
#include <cmath>

namespace holocap::reference {
namespace {

bool NearestPixel(const RefPinhole& k, const Eigen::Vector3d& p, int* u, int* v) {
  if (!(p.z() > 0)) return false;
  *u = static_cast<int>(std::floor(k.fx * p.x() / p.z() + k.cx + 0.5));
  *v = static_cast<int>(std::floor(k.fy * p.y() / p.z() + k.cy + 0.5));
  return *u >= 0 && *v >= 0 && *u < k.width && *v < k.height;
}

// The blend of bake_texels at world point pw with per-view weights wv(v); false when Σw ≤ min_weight.
template <class WeightOf>
bool BlendAt(const Eigen::Vector3d& pw, const std::vector<RefAtlasView>& views, const atlas::AtlasOptions& o,
             WeightOf wv_of, Eigen::Vector3d* out) {
  Eigen::Vector3d acc = Eigen::Vector3d::Zero();
  double wsum = 0;
  for (size_t v = 0; v < views.size(); ++v) {
    const double wv = wv_of(v);
    if (!(wv > 0)) continue;
    const RefAtlasView& view = views[v];
    const Eigen::Vector3d pd = view.world_T_depth.inverse() * pw;
    int du, dv;
    if (!NearestPixel(view.depth, pd, &du, &dv)) continue;
    const double dz = view.depth_m[static_cast<size_t>(dv) * view.depth.width + du];
    if (!(dz > 0) || std::abs(dz - pd.z()) > o.visibility_tolerance_m) continue;
    const Eigen::Vector3d pc = view.world_T_color.inverse() * pw;
    if (!(pc.z() > 0)) continue;
    const double fu = view.color.fx * pc.x() / pc.z() + view.color.cx;
    const double fv = view.color.fy * pc.y() / pc.z() + view.color.cy;
    const int cw = view.color.width, ch = view.color.height;
    if (!(fu >= 0 && fv >= 0 && fu <= cw - 1 && fv <= ch - 1)) continue;
    const int u0 = std::min(static_cast<int>(fu), cw - 2), v0 = std::min(static_cast<int>(fv), ch - 2);
    const double au = fu - u0, av = fv - v0;
    auto px = [&](int uu, int vv) {
      const uint8_t* p = &view.rgb[3 * (static_cast<size_t>(vv) * cw + uu)];
      return Eigen::Vector3d(p[0], p[1], p[2]);
    };
    const Eigen::Vector3d c = (1 - av) * ((1 - au) * px(u0, v0) + au * px(u0 + 1, v0)) +
                              av * ((1 - au) * px(u0, v0 + 1) + au * px(u0 + 1, v0 + 1));
    acc += wv * c;
    wsum += wv;
  }
  if (!(wsum > o.min_weight)) return false;
  *out = acc / wsum;
  return true;
}

uint8_t Q8(double v) { return static_cast<uint8_t>(std::clamp(v + 0.5, 0.0, 255.0)); }

}  // namespace

std::vector<Rgb8> ReferenceVertexColors(const TriangleMesh& mesh, const std::vector<RefAtlasView>& views,
                                        const atlas::AtlasOptions& o) {
  const std::vector<double> w = ReferenceVertexViewWeights(mesh, views, o);
  const size_t n = views.size();
  std::vector<Rgb8> out(mesh.vertices.size(), Rgb8{128, 128, 128});
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    if (mesh.colors.size() == mesh.vertices.size()) out[i] = mesh.colors[i];
    Eigen::Vector3d c;
    if (BlendAt(mesh.vertices[i].cast<double>(), views, o, [&](size_t v) { return w[i * n + v]; }, &c))
      out[i] = Rgb8{Q8(c.x()), Q8(c.y()), Q8(c.z())};
  }
  return out;
}

std::vector<double> ReferenceVertexViewWeights(const TriangleMesh& mesh, const std::vector<RefAtlasView>& views,
                                               const atlas::AtlasOptions& o) {
  const size_t nv = mesh.vertices.size(), n = views.size();
  std::vector<double> w(nv * n, 0.0);
  for (size_t i = 0; i < nv; ++i) {
    const Eigen::Vector3d p = mesh.vertices[i].cast<double>(), nrm = mesh.normals[i].cast<double>();
    for (size_t v = 0; v < n; ++v) {
      const RefAtlasView& view = views[v];
      if (view.rgb.empty()) continue;
      const double d = nrm.dot((view.world_T_color.translation() - p).normalized());
      if (d < o.min_normal_dot) continue;
      const Eigen::Vector3d pd = view.world_T_depth.inverse() * p;
      int u, r;
      if (!NearestPixel(view.depth, pd, &u, &r)) continue;
      int count = 0, total = 0;
      for (int dy = -o.discontinuity_radius_px; dy <= o.discontinuity_radius_px; dy += o.discontinuity_step_px) {
        for (int dx = -o.discontinuity_radius_px; dx <= o.discontinuity_radius_px; dx += o.discontinuity_step_px) {
          ++total;
          const int x = u + dx, y = r + dy;
          if (x < 0 || y < 0 || x >= view.depth.width || y >= view.depth.height) continue;
          const double z = view.depth_m[static_cast<size_t>(y) * view.depth.width + x];
          if (z > 0 && z < pd.z() - o.discontinuity_tolerance_m) ++count;
        }
      }
      const double disc = 1.0 - std::clamp(count / (0.4 * total), 0.0, 1.0);
      const double wn = std::pow(d, static_cast<double>(o.normal_exponent));
      w[i * n + v] = disc * wn * wn;
    }
  }
  return w;
}

ColorImage ReferenceBakeAtlas(const TriangleMesh& mesh, const std::vector<RefAtlasView>& views,
                              const atlas::AtlasLayout& layout, const atlas::AtlasOptions& o) {
  const std::vector<double> w = ReferenceVertexViewWeights(mesh, views, o);
  const size_t n = views.size();
  ColorImage out(layout.width, layout.height);
  for (int y = 0; y < layout.height; ++y) {
    for (int x = 0; x < layout.width; ++x) {
      const int64_t t = layout.TexelOwner(x, y);
      if (t < 0) continue;
      const Eigen::Vector2d c0 = layout.CornerTexel(t, 0).cast<double>(), c1 = layout.CornerTexel(t, 1).cast<double>(),
                            c2 = layout.CornerTexel(t, 2).cast<double>();
      const Eigen::Vector2d q(x + 0.5, y + 0.5), e1 = c1 - c0, e2 = c2 - c0, eq = q - c0;
      const double den = e1.x() * e2.y() - e1.y() * e2.x();
      double b1 = (eq.x() * e2.y() - eq.y() * e2.x()) / den, b2 = (e1.x() * eq.y() - e1.y() * eq.x()) / den;
      double b0 = 1 - b1 - b2;
      b0 = std::max(b0, 0.0), b1 = std::max(b1, 0.0), b2 = std::max(b2, 0.0);
      const double bs = b0 + b1 + b2;
      b0 /= bs, b1 /= bs, b2 /= bs;
      const Eigen::Vector3i& f = mesh.triangles[t];
      const Eigen::Vector3d pw = b0 * mesh.vertices[f[0]].cast<double>() + b1 * mesh.vertices[f[1]].cast<double>() +
                                 b2 * mesh.vertices[f[2]].cast<double>();
      Eigen::Vector3d col;
      double best = 0;
      for (size_t v = 0; v < n; ++v)
        best = std::max({best, w[f[0] * n + v], w[f[1] * n + v], w[f[2] * n + v]});
      const auto wv = [&](size_t v) {
        const double top = std::max({w[f[0] * n + v], w[f[1] * n + v], w[f[2] * n + v]});
        if (!(best > 0) || top < static_cast<double>(o.min_relative_weight) * best) return 0.0;
        return b0 * w[f[0] * n + v] + b1 * w[f[1] * n + v] + b2 * w[f[2] * n + v];
      };
      if (!BlendAt(pw, views, o, wv, &col)) {
        auto vc = [&](int k) {
          if (mesh.colors.size() != mesh.vertices.size()) return Eigen::Vector3d(128, 128, 128);
          const Rgb8& c = mesh.colors[f[k]];
          return Eigen::Vector3d(c.r, c.g, c.b);
        };
        col = b0 * vc(0) + b1 * vc(1) + b2 * vc(2);
      }
      out.at(x, y) = Rgb8{Q8(col.x()), Q8(col.y()), Q8(col.z())};
    }
  }
  return out;
}

namespace {

// Bilinear RGB at colour pixel (fu, fv) as refine_sample; false outside [0, w − 1] × [0, h − 1].
bool SampleRgb(const RefAtlasView& view, double fu, double fv, Eigen::Vector3d* out) {
  const int cw = view.color.width, ch = view.color.height;
  if (!(fu >= 0 && fv >= 0 && fu <= cw - 1 && fv <= ch - 1)) return false;
  const int u0 = std::clamp(static_cast<int>(fu), 0, cw - 2), v0 = std::clamp(static_cast<int>(fv), 0, ch - 2);
  const double au = fu - u0, av = fv - v0;
  auto px = [&](int uu, int vv) {
    const uint8_t* p = &view.rgb[3 * (static_cast<size_t>(vv) * cw + uu)];
    return Eigen::Vector3d(p[0], p[1], p[2]);
  };
  *out = (1 - av) * ((1 - au) * px(u0, v0) + au * px(u0 + 1, v0)) + av * ((1 - au) * px(u0, v0 + 1) + au * px(u0 + 1, v0 + 1));
  return true;
}

}  // namespace

std::vector<Eigen::Vector2d> ReferencePhotometricTargets(const TriangleMesh& mesh, const std::vector<RefAtlasView>& views,
                                                         const atlas::RefineOptions& o) {
  std::vector<Eigen::Vector2d> out(mesh.vertices.size(), Eigen::Vector2d::Zero());
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Eigen::Vector3d p = mesh.vertices[i].cast<double>();
    const Eigen::Vector3d n = mesh.normals[i].cast<double>();
    std::vector<std::pair<size_t, double>> vis;  // view, weight (n·v)²
    for (size_t v = 0; v < views.size(); ++v) {
      const RefAtlasView& view = views[v];
      if (view.rgb.empty()) continue;
      const double d = n.dot((view.world_T_color.translation() - p).normalized());
      if (!(d >= o.min_normal_dot)) continue;
      int du, dv;
      if (!NearestPixel(view.depth, view.world_T_depth.inverse() * p, &du, &dv)) continue;
      const double dz = view.depth_m[static_cast<size_t>(dv) * view.depth.width + du];
      const double z = (view.world_T_depth.inverse() * p).z();
      if (!(dz > 0) || std::abs(dz - z) > o.visibility_tolerance_m) continue;
      vis.push_back({v, d * d});
    }
    if (static_cast<int>(vis.size()) < o.min_views) continue;
    Eigen::Vector3d t1 = std::abs(n.x()) > std::abs(n.z()) ? Eigen::Vector3d(-n.y(), n.x(), 0) : Eigen::Vector3d(0, -n.z(), n.y());
    t1.normalize();
    const Eigen::Vector3d t2 = n.cross(t1);
    const Eigen::Vector3d patch[5] = {Eigen::Vector3d::Zero(), o.patch_m * t1, -o.patch_m * t1, o.patch_m * t2,
                                      -o.patch_m * t2};
    const double step = static_cast<double>(o.range_m) / o.steps;
    // Cost at offset index k, as refine_cost; −1 when a point leaves a view; *contrast at k = 0.
    auto cost_at = [&](int k, double* contrast) {
      const Eigen::Vector3d y = p + (step * k) * n;
      double c = 0;
      Eigen::Vector3d centre = Eigen::Vector3d::Zero();
      for (int q = 0; q < 5; ++q) {
        std::vector<Eigen::Vector3d> cols;
        Eigen::Vector3d sum = Eigen::Vector3d::Zero();
        double ws = 0;
        for (const auto& [v, w] : vis) {
          const Eigen::Vector3d pc = views[v].world_T_color.inverse() * (y + patch[q]);
          Eigen::Vector3d col;
          if (!(pc.z() > 0) || !SampleRgb(views[v], views[v].color.fx * pc.x() / pc.z() + views[v].color.cx,
                                          views[v].color.fy * pc.y() / pc.z() + views[v].color.cy, &col))
            return -1.0;
          cols.push_back(col);
          sum += w * col;
          ws += w;
        }
        const Eigen::Vector3d mean = sum / ws;
        double var = 0;
        for (size_t a = 0; a < vis.size(); ++a) var += vis[a].second * (cols[a] - mean).squaredNorm();
        c += var / ws;
        if (contrast != nullptr) {
          if (q == 0) centre = mean;
          else *contrast = std::max(*contrast, (mean - centre).norm());
        }
      }
      return c;
    };
    double contrast = 0;
    const double c0 = cost_at(0, &contrast);
    if (c0 < 0 || contrast < o.min_contrast) continue;
    const int kmax = o.steps & ~1;
    std::vector<double> coarse;  // k = −kmax, …, kmax in steps of 2
    bool ok = true;
    for (int k = -kmax; k <= kmax && ok; k += 2) {
      const double c = k == 0 ? c0 : cost_at(k, nullptr);
      ok = c >= 0;
      coarse.push_back(c);
    }
    if (!ok) continue;
    const int bi = static_cast<int>(std::min_element(coarse.begin(), coarse.end()) - coarse.begin());
    const int best = -kmax + 2 * bi;
    if (best == -kmax || best == kmax) continue;
    std::vector<double> sorted = coarse;
    std::sort(sorted.begin(), sorted.end());
    const double med = sorted[sorted.size() / 2];
    const double distinct = (med - coarse[bi]) / (med + 1e-3);
    if (!(distinct >= o.min_distinctness)) continue;
    const double a = cost_at(best - 1, nullptr), c = cost_at(best + 1, nullptr);
    if (a < 0 || c < 0) continue;
    const double b = coarse[bi];
    double t = best;
    const double den = a - 2 * b + c;
    if (den > 0) t += std::clamp(0.5 * (a - c) / den, -1.0, 1.0);
    out[i] = {step * t, distinct};
  }
  return out;
}

std::vector<double> ReferenceRefineOffsets(const TriangleMesh& mesh, const std::vector<Eigen::Vector2d>& targets,
                                           const atlas::RefineOptions& o) {
  std::vector<int> start, nb;
  atlas::MeshAdjacency(mesh, &start, &nb);
  const size_t n = mesh.vertices.size();
  std::vector<double> in(n, 0), out(n, 0);
  const int iterations = std::max(o.smooth_iterations, 1);
  const double lambda = o.smooth_iterations == 0 ? 0.0 : o.smooth_weight;
  for (int it = 0; it < iterations; ++it) {
    for (size_t v = 0; v < n; ++v) {
      double num = targets[v].y() * targets[v].x(), den = targets[v].y();
      for (int j = start[v]; j < start[v + 1]; ++j) {
        num += lambda * in[nb[j]];
        den += lambda;
      }
      out[v] = den > 0 ? num / den : 0;
    }
    std::swap(in, out);
  }
  for (double& x : in) x = std::clamp(x, -static_cast<double>(o.range_m), static_cast<double>(o.range_m));
  return in;
}

}  // namespace holocap::reference
