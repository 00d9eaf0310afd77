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

}  // namespace holocap::reference
