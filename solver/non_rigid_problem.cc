// NonRigidProblem: host energy, association and normal equations. See solver/non_rigid_problem.h.
//
// The float association code below (WarpKeySurface, AssociateData) mirrors
// solver/kernels/non_rigid_device.cl operation for operation (explicit multiply/add order, no fused
// multiply-add, the same rounding to pixels and µm), so that the host and device backends pick the
// same (vertex, view) pairs; everything after the association is double precision.
#include "solver/non_rigid_problem.h"

#include <fmt/format.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <limits>

namespace holocap::solver {
namespace {

Eigen::Matrix3d Hat(const Eigen::Vector3d& w) {
  Eigen::Matrix3d m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}

// Row-major 3×4 float rows of a rigid transform, as the device receives them.
struct Rows34 {
  float m[12];
  explicit Rows34(const Transform& t) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) m[r * 4 + c] = static_cast<float>(t.linear()(r, c));
      m[r * 4 + 3] = static_cast<float>(t.translation()(r));
    }
  }
  // ((m0·x + m1·y) + m2·z) + t: the device's order.
  Eigen::Vector3f Apply(const Eigen::Vector3f& p) const {
    Eigen::Vector3f o;
    for (int r = 0; r < 3; ++r) {
      float acc = m[r * 4] * p.x();
      acc = acc + m[r * 4 + 1] * p.y();
      acc = acc + m[r * 4 + 2] * p.z();
      o(r) = acc + m[r * 4 + 3];
    }
    return o;
  }
  Eigen::Vector3f Rotate(const Eigen::Vector3f& p) const {
    Eigen::Vector3f o;
    for (int r = 0; r < 3; ++r) {
      float acc = m[r * 4] * p.x();
      acc = acc + m[r * 4 + 1] * p.y();
      o(r) = acc + m[r * 4 + 2] * p.z();
    }
    return o;
  }
};

Eigen::Vector3f MatVec(const Eigen::Matrix3f& R, const Eigen::Vector3f& p) {
  Eigen::Vector3f o;
  for (int r = 0; r < 3; ++r) {
    float acc = R(r, 0) * p.x();
    acc = acc + R(r, 1) * p.y();
    o(r) = acc + R(r, 2) * p.z();
  }
  return o;
}

float Dot3(const Eigen::Vector3f& a, const Eigen::Vector3f& b) {
  float acc = a.x() * b.x();
  acc = acc + a.y() * b.y();
  return acc + a.z() * b.z();
}

int DepthMicrons(float z) { return static_cast<int>(z * 1.0e6f); }

// A scalar residual's Jacobian from ∂ṽ/∂x_k (rb->jacobian, 3×6 per node): row 0 = dᵀ ∂ṽ/∂x_k with
// d = ∂r/∂ṽ, the other rows cleared.
void ToScalarRow(const Eigen::Vector3d& d, ResidualBlock* rb) {
  for (int s = 0; s < rb->num_nodes; ++s) {
    const Eigen::Matrix<double, 1, 6> row = d.transpose() * rb->jacobian[s];
    rb->jacobian[s].setZero();
    rb->jacobian[s].row(0) = row;
  }
}

}  // namespace

double RobustRho(double s, double tau) {
  if (tau <= 0) return s;
  const double t2 = tau * tau;
  return s < t2 ? s * (1.0 - s / (2.0 * t2)) : 0.5 * t2;
}

double RobustRhoDerivative(double s, double tau) {
  if (tau <= 0) return 1.0;
  const double t2 = tau * tau;
  return s < t2 ? 1.0 - s / t2 : 0.0;
}

std::vector<float> RegularizerEdgeWeights(const fusion::DeformationGraph& graph, const BlockSparseStructure& structure,
                                          const fusion::WarpField& start, float sigma_m) {
  std::vector<float> w(structure.num_edges());
  const double inv = 1.0 / (2.0 * double(sigma_m) * sigma_m);
  for (int e = 0; e < structure.num_edges(); ++e) {
    const int i = structure.edge_source[e], j = structure.edge_target[e];
    const Eigen::Vector3d pi = (graph.node_positions[i] + start.node_translations[i]).cast<double>();
    const Eigen::Vector3d pj = (graph.node_positions[j] + start.node_translations[j]).cast<double>();
    w[e] = static_cast<float>(std::exp(-(pi - pj).squaredNorm() * inv));
  }
  return w;
}

void WarpKeySurface(const NonRigidProblem& problem, const fusion::WarpField& warp, std::vector<Eigen::Vector3f>* warped,
                    std::vector<Eigen::Vector3f>* warped_normals) {
  const fusion::DeformationGraph& graph = *problem.graph;
  const Rows34 global(warp.global);
  const int nv = static_cast<int>(problem.vertices.size());
  warped->resize(nv);
  warped_normals->resize(nv);
  for (int v = 0; v < nv; ++v) {
    const Eigen::Vector3f& x = problem.vertices[v];
    const Eigen::Vector3f& n = problem.normals[v];
    Eigen::Vector3f b = Eigen::Vector3f::Zero(), nb = Eigen::Vector3f::Zero();
    float total = 0.0f;
    for (int s = 0; s < fusion::kSkinNeighbours; ++s) {
      const int k = graph.vertex_nodes[v][s];
      if (k < 0) continue;
      const float w = graph.vertex_weights[v][s];
      const Eigen::Vector3f& g = graph.node_positions[k];
      const Eigen::Vector3f a = MatVec(warp.node_rotations[k], x - g);
      const Eigen::Vector3f& t = warp.node_translations[k];
      for (int c = 0; c < 3; ++c) b(c) = b(c) + w * ((a(c) + g(c)) + t(c));
      const Eigen::Vector3f rn = MatVec(warp.node_rotations[k], n);
      for (int c = 0; c < 3; ++c) nb(c) = nb(c) + w * rn(c);
      total = total + w;
    }
    if (!(total > 0.0f)) {
      b = x;
      nb = n;
    }
    (*warped)[v] = global.Apply(b);
    const Eigen::Vector3f gn = global.Rotate(nb);
    const float len = std::sqrt(Dot3(gn, gn));
    (*warped_normals)[v] = len > 0.0f ? Eigen::Vector3f(gn / len) : Eigen::Vector3f::Zero();
  }
}

std::vector<DataPair> AssociateData(const NonRigidProblem& problem, const fusion::WarpField& warp) {
  std::vector<Eigen::Vector3f> warped, warped_n;
  WarpKeySurface(problem, warp, &warped, &warped_n);
  const NonRigidOptions& o = problem.options;
  const int nv = static_cast<int>(warped.size());
  const int r = o.zbuffer_splat_radius_px;
  const int slack_um = DepthMicrons(o.visibility_slack_m);
  const float gate2 = o.distance_gate_m * o.distance_gate_m;
  std::vector<DataPair> pairs;
  for (int view = 0; view < static_cast<int>(problem.views.size()); ++view) {
    const HostView& hv = problem.views[view];
    const cl::CameraParams& cam = hv.camera;
    const Rows34 depth_T_world(hv.world_T_depth.inverse());
    const Rows34 world_T_depth(hv.world_T_depth);
    const int w = cam.width, h = cam.height;
    std::vector<int32_t> zbuf(static_cast<size_t>(w) * h, INT_MAX);
    auto project = [&](const Eigen::Vector3f& pw, Eigen::Vector3f* pc, int* px, int* py) {
      *pc = depth_T_world.Apply(pw);
      if (!(pc->z() > o.min_camera_depth_m) || !(pc->z() < 2000.0f)) return false;
      const float u = cam.fx * pc->x() / pc->z() + cam.cx;
      const float vv = cam.fy * pc->y() / pc->z() + cam.cy;
      if (!(std::fabs(u) < 1e6f) || !(std::fabs(vv) < 1e6f)) return false;
      *px = static_cast<int>(std::floor(u + 0.5f));
      *py = static_cast<int>(std::floor(vv + 0.5f));
      return true;
    };
    for (int v = 0; v < nv; ++v) {
      Eigen::Vector3f pc;
      int px, py;
      if (!project(warped[v], &pc, &px, &py)) continue;
      const int z = DepthMicrons(pc.z());
      for (int dy = -r; dy <= r; ++dy)
        for (int dx = -r; dx <= r; ++dx) {
          const int x = px + dx, y = py + dy;
          if (x < 0 || y < 0 || x >= w || y >= h) continue;
          int32_t& zb = zbuf[static_cast<size_t>(y) * w + x];
          zb = std::min(zb, z);
        }
    }
    for (int v = 0; v < nv; ++v) {
      Eigen::Vector3f pc;
      int px, py;
      if (!project(warped[v], &pc, &px, &py)) continue;
      if (px < 0 || py < 0 || px >= w || py >= h) continue;
      const size_t pix = static_cast<size_t>(py) * w + px;
      if (DepthMicrons(pc.z()) > zbuf[pix] + slack_um) continue;  // hidden behind the warped surface
      const cl::Float4 dv = hv.vertex[pix], dn = hv.normal[pix];
      if (!(dv.w > 0.0f) || !(dn.w > 0.0f)) continue;
      const Eigen::Vector3f d(dv.x, dv.y, dv.z), nd(dn.x, dn.y, dn.z);
      if (!d.allFinite() || !nd.allFinite()) continue;
      const Eigen::Vector3f pw = world_T_depth.Apply(d);
      const Eigen::Vector3f nw = world_T_depth.Rotate(nd);
      const Eigen::Vector3f diff = pw - warped[v];
      if (!(Dot3(diff, diff) < gate2)) continue;
      if (!(Dot3(warped_n[v], nw) > o.normal_gate)) continue;
      pairs.push_back({v, view, pw.cast<double>(), nw.cast<double>(), static_cast<int32_t>(pix)});
    }
  }
  return pairs;
}

std::vector<HostHullView> ComputeHullFields(const std::vector<HostView>& views, int radius_px) {
  std::vector<HostHullView> out;
  const int r = radius_px;
  int norm = 1;
  for (int i = 0; i < 6; ++i) norm *= 2 * r + 1;
  for (const HostView& hv : views) {
    const int w = hv.camera.width, h = hv.camera.height;
    const size_t n = static_cast<size_t>(w) * h;
    std::vector<int> a(n), b(n);
    const bool sil = hv.silhouette.size() == n;
    for (size_t i = 0; i < n; ++i) a[i] = sil ? (hv.silhouette[i] != 0 ? 0 : 1) : (hv.vertex[i].w > 0.0f ? 0 : 1);
    // The carving depth: the minimum valid depth within ±kCarveRadius, rows then columns (hull_min_line).
    constexpr int kCarveRadius = 2;
    constexpr float kInf = std::numeric_limits<float>::infinity();
    std::vector<float> za(n), zb(n);
    for (size_t i = 0; i < n; ++i) za[i] = hv.vertex[i].w > 0.0f ? hv.vertex[i].z : kInf;
    auto min_line = [&](const std::vector<float>& in, std::vector<float>* out, bool columns) {
      const int length = columns ? h : w, step = columns ? w : 1;
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
          const int at = columns ? y : x, i = y * w + x;
          float m = kInf;
          for (int k = std::max(at - kCarveRadius, 0); k <= std::min(at + kCarveRadius, length - 1); ++k)
            m = std::min(m, in[i + (k - at) * step]);
          (*out)[i] = m;
        }
    };
    min_line(za, &zb, false);
    min_line(zb, &za, true);
    for (int round = 0; round < 3; ++round) {
      for (int y = 0; y < h; ++y) {  // hull_box_rows
        const int* row = a.data() + static_cast<size_t>(y) * w;
        int* o = b.data() + static_cast<size_t>(y) * w;
        int s = 0;
        for (int k = -r; k <= r; ++k) s += row[std::clamp(k, 0, w - 1)];
        for (int x = 0; x < w; ++x) {
          o[x] = s;
          s += row[std::min(x + r + 1, w - 1)] - row[std::max(x - r, 0)];
        }
      }
      for (int x = 0; x < w; ++x) {  // hull_box_cols
        int s = 0;
        for (int k = -r; k <= r; ++k) s += b[static_cast<size_t>(std::clamp(k, 0, h - 1)) * w + x];
        for (int y = 0; y < h; ++y) {
          a[static_cast<size_t>(y) * w + x] = s;
          s += b[static_cast<size_t>(std::min(y + r + 1, h - 1)) * w + x] - b[static_cast<size_t>(std::max(y - r, 0)) * w + x];
        }
      }
    }
    HostHullView out_view;
    out_view.camera = hv.camera;
    const Rows34 T(hv.world_T_depth.inverse());
    std::copy(T.m, T.m + 12, out_view.depth_T_world.begin());
    out_view.texels.resize(n);
    for (size_t i = 0; i < n; ++i)
      out_view.texels[i] = Eigen::Vector2f(static_cast<float>(a[i]) / static_cast<float>(norm),
                                           std::isfinite(za[i]) ? za[i] : 0.0f);
    out.push_back(std::move(out_view));
  }
  return out;
}

namespace {

constexpr float kHullLevel = 0.7f;  // HULL_LEVEL of the kernel file

// hull_view_free of the kernel file.
float HullViewFree(const HostHullView& hv, const Eigen::Vector3f& X, const NonRigidOptions& o, float inv_ramp) {
  Rows34 T(Transform::Identity());
  std::copy(hv.depth_T_world.begin(), hv.depth_T_world.end(), T.m);
  const Eigen::Vector3f pc = T.Apply(X);
  if (!(pc.z() > o.min_camera_depth_m)) return 0.0f;
  const cl::CameraParams& cam = hv.camera;
  const float u = cam.fx * pc.x() / pc.z() + cam.cx;
  const float v = cam.fy * pc.y() / pc.z() + cam.cy;
  const int w = cam.width, h = cam.height;
  if (!(u >= 0.0f) || !(v >= 0.0f) || !(u <= static_cast<float>(w - 1)) || !(v <= static_cast<float>(h - 1)))
    return 0.0f;
  const int x0 = static_cast<int>(u), y0 = static_cast<int>(v);
  const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
  const float ax = u - static_cast<float>(x0), ay = v - static_cast<float>(y0);
  auto at = [&](int x, int y) { return hv.texels[static_cast<size_t>(y) * w + x]; };
  const float s00 = at(x0, y0).x(), s10 = at(x1, y0).x(), s01 = at(x0, y1).x(), s11 = at(x1, y1).x();
  const float s0 = s00 + ax * (s10 - s00);
  const float s1 = s01 + ax * (s11 - s01);
  const float s = s0 + ay * (s1 - s0);
  float f = std::clamp((s - kHullLevel) * (1.0f / (1.0f - kHullLevel)), 0.0f, 1.0f);
  const int xn = std::min(static_cast<int>(u + 0.5f), w - 1), yn = std::min(static_cast<int>(v + 0.5f), h - 1);
  const float d = at(xn, yn).y();
  if (d > 0.0f) f = std::max(f, std::clamp(((d - o.hull_carve_margin_m) - pc.z()) * inv_ramp, 0.0f, 1.0f));
  return f;
}

}  // namespace

float HullValue(const std::vector<HostHullView>& hull, const Eigen::Vector3f& X, const NonRigidOptions& o) {
  const float inv_ramp = 1.0f / o.hull_carve_ramp_m;
  float keep = 1.0f;
  for (const HostHullView& hv : hull) keep = keep * (1.0f - HullViewFree(hv, X, o, inv_ramp));
  return 1.0f - keep;
}

Eigen::Vector3f HullGradient(const std::vector<HostHullView>& hull, const Eigen::Vector3f& X, const NonRigidOptions& o) {
  const float e = o.hull_step_m;
  const float inv = 1.0f / (2.0f * e);
  Eigen::Vector3f g;
  for (int c = 0; c < 3; ++c) {
    Eigen::Vector3f plus = X, minus = X;
    plus(c) = X(c) + e;
    minus(c) = X(c) - e;
    g(c) = (HullValue(hull, plus, o) - HullValue(hull, minus, o)) * inv;
  }
  return g;
}

std::vector<ResidualBlock> BuildResidualBlocks(const NonRigidProblem& problem, const BlockSparseStructure& structure,
                                               const fusion::WarpField& warp, const std::vector<DataPair>& pairs) {
  const fusion::DeformationGraph& graph = *problem.graph;
  const NonRigidOptions& o = problem.options;
  const Eigen::Matrix3d GR = warp.global.linear();
  // ṽ and ∂ṽ/∂x_k (3×6) of a vertex, double precision.
  auto vertex_jacobian = [&](int v, ResidualBlock* rb) {
    const Eigen::Vector3d x = problem.vertices[v].cast<double>();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    double total = 0;
    rb->num_nodes = 0;
    for (int s = 0; s < fusion::kSkinNeighbours; ++s) {
      const int k = graph.vertex_nodes[v][s];
      if (k < 0) continue;
      const double w = graph.vertex_weights[v][s];
      const Eigen::Vector3d g = graph.node_positions[k].cast<double>();
      const Eigen::Vector3d a = warp.node_rotations[k].cast<double>() * (x - g);
      b += w * (a + g + warp.node_translations[k].cast<double>());
      total += w;
      Eigen::Matrix<double, 3, 6> B;
      B.leftCols<3>() = -w * GR * Hat(a);
      B.rightCols<3>() = w * GR;
      rb->nodes[rb->num_nodes] = k;
      rb->jacobian[rb->num_nodes] = B;
      ++rb->num_nodes;
    }
    if (!(total > 0)) b = x;
    return Eigen::Vector3d(warp.global * b);
  };
  std::vector<ResidualBlock> blocks;
  blocks.reserve(pairs.size() + problem.correspondences.size() + structure.num_edges());
  if (o.data_weight > 0) {
    for (const DataPair& p : pairs) {
      ResidualBlock rb;
      rb.term = Term::kData;
      rb.rows = 1;
      const Eigen::Vector3d vt = vertex_jacobian(p.vertex, &rb);
      rb.f = Eigen::Vector3d(p.normal.dot(p.point - vt), 0, 0);
      ToScalarRow(-p.normal, &rb);
      rb.weight = o.data_weight;
      rb.tau = 0;
      blocks.push_back(rb);
    }
  }
  if (o.corr_weight > 0) {
    for (const Correspondence& c : problem.correspondences) {
      if (!(c.confidence > 0)) continue;
      ResidualBlock rb;
      rb.term = Term::kCorr;
      rb.rows = 3;
      const Eigen::Vector3d vt = vertex_jacobian(c.vertex, &rb);
      rb.f = vt - c.target.cast<double>();
      rb.weight = double(o.corr_weight) * c.confidence;
      rb.tau = o.corr_tau_m;
      blocks.push_back(rb);
    }
  }
  if (o.hull_weight > 0 && !problem.hull.empty()) {
    // The vertices without a data residual, at the float warp the association used (the device's).
    std::vector<char> associated(problem.vertices.size(), 0);
    if (o.data_weight > 0)
      for (const DataPair& p : pairs) associated[p.vertex] = 1;
    std::vector<Eigen::Vector3f> warped, warped_n;
    WarpKeySurface(problem, warp, &warped, &warped_n);
    for (size_t v = 0; v < problem.vertices.size(); ++v) {
      if (associated[v]) continue;
      const float h = HullValue(problem.hull, warped[v], o);
      const Eigen::Vector3f g = HullGradient(problem.hull, warped[v], o);
      if (h == 0.0f && g.isZero(0.0f)) continue;
      ResidualBlock rb;
      rb.term = Term::kHull;
      rb.rows = 1;
      vertex_jacobian(static_cast<int>(v), &rb);
      rb.f = Eigen::Vector3d(h, 0, 0);
      ToScalarRow(g.cast<double>(), &rb);
      rb.weight = o.hull_weight;
      rb.tau = 0;
      blocks.push_back(rb);
    }
  }
  // E_color rides on the data term's associations (the device computes it in nr_data_view), so
  // it is off with the data term.
  if (o.color_weight > 0 && o.data_weight > 0 && problem.intensities.size() == problem.vertices.size()) {
    for (const DataPair& p : pairs) {
      if (p.pixel < 0 || p.view < 0 || p.view >= static_cast<int>(problem.views.size())) continue;
      const HostView& hv = problem.views[p.view];
      if (hv.intensity.empty()) continue;
      const float I = hv.intensity[p.pixel], c = problem.intensities[p.vertex];
      if (!(I > 0.0f) || !(c > 0.0f)) continue;
      ResidualBlock rb;
      rb.term = Term::kColor;
      rb.rows = 1;
      const Eigen::Vector3d vt = vertex_jacobian(p.vertex, &rb);
      // ∂I/∂ṽ = (g_u ∂u/∂X + g_v ∂v/∂X) R_dw with X = T_dw ṽ (depth camera frame).
      const Transform depth_T_world = hv.world_T_depth.inverse();
      const Eigen::Vector3d X = depth_T_world * vt;
      const cl::CameraParams& cam = hv.camera;
      const double iz = 1.0 / X.z();
      const Eigen::Vector3d du(cam.fx * iz, 0, -cam.fx * X.x() * iz * iz);
      const Eigen::Vector3d dv(0, cam.fy * iz, -cam.fy * X.y() * iz * iz);
      const double gu = hv.gradient[2 * static_cast<size_t>(p.pixel)], gv = hv.gradient[2 * static_cast<size_t>(p.pixel) + 1];
      const Eigen::Vector3d g = depth_T_world.linear().transpose() * (gu * du + gv * dv);
      rb.f = Eigen::Vector3d(double(I) - double(c), 0, 0);
      ToScalarRow(g, &rb);
      rb.weight = o.color_weight;
      rb.tau = o.color_tau;
      blocks.push_back(rb);
    }
  }
  if (o.reg_weight > 0) {
    for (int e = 0; e < structure.num_edges(); ++e) {
      const int i = structure.edge_source[e], j = structure.edge_target[e];
      const Eigen::Vector3d gi = graph.node_positions[i].cast<double>(), gj = graph.node_positions[j].cast<double>();
      const Eigen::Vector3d d = warp.node_rotations[i].cast<double>() * (gj - gi);
      ResidualBlock rb;
      rb.term = Term::kReg;
      rb.rows = 3;
      rb.f = d + gi + warp.node_translations[i].cast<double>() - gj - warp.node_translations[j].cast<double>();
      rb.num_nodes = 2;
      rb.nodes[0] = i;
      rb.nodes[1] = j;
      rb.jacobian[0].leftCols<3>() = -Hat(d);
      rb.jacobian[0].rightCols<3>() = Eigen::Matrix3d::Identity();
      rb.jacobian[1].leftCols<3>().setZero();
      rb.jacobian[1].rightCols<3>() = -Eigen::Matrix3d::Identity();
      rb.weight = double(o.reg_weight) * problem.edge_weights[e];
      rb.tau = o.reg_tau_m;
      blocks.push_back(rb);
    }
  }
  return blocks;
}

TermEnergies EvaluateEnergies(const std::vector<ResidualBlock>& blocks, int data_residuals) {
  TermEnergies e;
  for (const ResidualBlock& b : blocks) {
    const double s = b.f.head(b.rows).squaredNorm();
    const double c = b.weight * RobustRho(s, b.tau);
    switch (b.term) {
      case Term::kData: e.data += c; break;
      case Term::kCorr: e.corr += c; break;
      case Term::kReg: e.reg += c; break;
      case Term::kHull: e.hull += c; break;
      case Term::kColor: e.color += c; break;
    }
  }
  e.total = e.data + e.corr + e.reg + e.hull + e.color;
  e.data_residuals = data_residuals;
  return e;
}

Status AssembleNormalEquations(const BlockSparseStructure& structure, const std::vector<ResidualBlock>& blocks,
                               std::vector<Matrix6d>* jtj, Eigen::VectorXd* jtr) {
  jtj->assign(structure.num_blocks(), Matrix6d::Zero());
  jtr->setZero(6 * structure.num_nodes);
  for (const ResidualBlock& b : blocks) {
    const int rows = b.rows;
    const double s = b.f.head(rows).squaredNorm();
    const double k = b.weight * RobustRhoDerivative(s, b.tau);
    if (k == 0) continue;
    for (int p = 0; p < b.num_nodes; ++p) {
      const auto Jp = b.jacobian[p].topRows(rows);
      jtr->segment<6>(6 * b.nodes[p]) += k * Jp.transpose() * b.f.head(rows);
      for (int q = 0; q < b.num_nodes; ++q) {
        if (b.nodes[p] > b.nodes[q]) continue;
        const int blk = structure.Find(b.nodes[p], b.nodes[q]);
        if (blk < 0)
          return InvalidArgumentError(fmt::format("AssembleNormalEquations: nodes {} and {} share a residual but "
                                                  "have no block; rebuild the BlockSparseStructure from this graph",
                                                  b.nodes[p], b.nodes[q]));
        (*jtj)[blk] += k * Jp.transpose() * b.jacobian[q].topRows(rows);
      }
    }
  }
  return OkStatus();
}

Eigen::VectorXd MultiplyBlockSparse(const BlockSparseStructure& structure, const std::vector<Matrix6d>& jtj,
                                    const Eigen::VectorXd& x) {
  Eigen::VectorXd y = Eigen::VectorXd::Zero(x.size());
  for (int b = 0; b < structure.num_blocks(); ++b) {
    const int r = structure.block_row[b], c = structure.block_col[b];
    y.segment<6>(6 * r) += jtj[b] * x.segment<6>(6 * c);
    if (r != c) y.segment<6>(6 * c) += jtj[b].transpose() * x.segment<6>(6 * r);
  }
  return y;
}

fusion::WarpField ApplyIncrement(const fusion::WarpField& warp, const Eigen::VectorXd& x) {
  fusion::WarpField out = warp;
  for (int k = 0; k < warp.num_nodes(); ++k) {
    const Eigen::Matrix3d R = So3Exp(x.segment<3>(6 * k)) * warp.node_rotations[k].cast<double>();
    out.node_rotations[k] = R.cast<float>();
    out.node_translations[k] = (warp.node_translations[k].cast<double>() + x.segment<3>(6 * k + 3)).cast<float>();
  }
  return out;
}

}  // namespace holocap::solver
