#include "reference/align_rigid_reference.h"

#include <Eigen/Geometry>
#include <cmath>

namespace holocap::reference {
namespace {

Eigen::Vector3d V3(const cl::Float4& v) { return {v.x, v.y, v.z}; }

void Add(const Eigen::Matrix<double, 6, 1>& J, double r, RigidSystem* s) {
  s->jtj += J * J.transpose();
  s->jtr += J * r;
}

}  // namespace

RigidSystem RigidNormalEquations(const RigidLiveMaps& live, const RigidModelMaps& model,
                                 const Transform& reference_T_live, const RigidGates& g) {
  RigidSystem s;
  const Eigen::Matrix3d R = reference_T_live.linear();
  const Eigen::Vector3d t = reference_T_live.translation();
  const cl::CameraParams& lc = live.camera;
  const cl::CameraParams& mc = model.camera;
  const int w = lc.width, h = lc.height;
  for (int i = 0; i < w * h; ++i) {
    // Point-to-plane ICP, projective association into the model.
    if (live.vertex[i].w > 0 && live.normal[i].w > 0) {
      const Eigen::Vector3d p = R * V3(live.vertex[i]) + t;
      if (p.z() > 0) {
        const int u = static_cast<int>(std::floor(mc.fx * p.x() / p.z() + mc.cx + 0.5));
        const int v = static_cast<int>(std::floor(mc.fy * p.y() / p.z() + mc.cy + 0.5));
        if (u >= 0 && v >= 0 && u < mc.width && v < mc.height) {
          const int j = v * mc.width + u;
          if (model.vertex[j].w > 0 && model.normal[j].w > 0) {
            const Eigen::Vector3d m = V3(model.vertex[j]), n = V3(model.normal[j]);
            const Eigen::Vector3d diff = p - m;
            if (diff.norm() < g.distance_gate_m && (R * V3(live.normal[i])).dot(n) > g.cos_angle_gate) {
              const double r = n.dot(diff);
              Eigen::Matrix<double, 6, 1> J;
              J << p.cross(n), n;
              Add(J, r, &s);
              s.icp_sq_sum += r * r;
              ++s.icp_inliers;
            }
          }
        }
      }
    }
    // Photometric: the model point warped into the live image, bilinear intensity and gradient.
    if (g.photometric_weight > 0 && model.vertex[i].w > 0 && model.intensity[i] > 0) {
      const Eigen::Vector3d m = V3(model.vertex[i]);
      const Eigen::Vector3d q = R.transpose() * (m - t);
      if (q.z() <= 0) continue;
      const double ux = lc.fx * q.x() / q.z() + lc.cx, uy = lc.fy * q.y() / q.z() + lc.cy;
      const int x0 = static_cast<int>(std::floor(ux)), y0 = static_cast<int>(std::floor(uy));
      if (ux < 0 || uy < 0 || x0 + 1 >= w || y0 + 1 >= h) continue;
      const int c[4] = {y0 * w + x0, y0 * w + x0 + 1, (y0 + 1) * w + x0, (y0 + 1) * w + x0 + 1};
      bool ok = true;
      for (int k : c) ok = ok && live.intensity[k] > 0;
      const int near = static_cast<int>(std::floor(uy + 0.5)) * w + static_cast<int>(std::floor(ux + 0.5));
      const double dz = live.depth_m[near];
      if (!ok || !(dz > 0) || std::abs(dz - q.z()) >= g.photometric_depth_gate_m) continue;
      const double ax = ux - x0, ay = uy - y0;
      const double wt[4] = {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay};
      double il = 0, gu = 0, gv = 0;
      for (int k = 0; k < 4; ++k) {
        il += wt[k] * live.intensity[c[k]];
        gu += wt[k] * live.gradient[2 * c[k]];
        gv += wt[k] * live.gradient[2 * c[k] + 1];
      }
      const double res = il - model.intensity[i];
      if (std::abs(res) >= g.photometric_max_residual) continue;
      // ∂π/∂q, then ∂q/∂ω = Rᵀ[m]×, ∂q/∂υ = −Rᵀ.
      Eigen::Matrix<double, 2, 3> dpi;
      dpi << lc.fx / q.z(), 0, -lc.fx * q.x() / (q.z() * q.z()), 0, lc.fy / q.z(), -lc.fy * q.y() / (q.z() * q.z());
      Eigen::Matrix3d mx;
      mx << 0, -m.z(), m.y(), m.z(), 0, -m.x(), -m.y(), m.x(), 0;
      Eigen::Matrix<double, 3, 6> dq;
      dq << R.transpose() * mx, -R.transpose();
      const Eigen::Matrix<double, 1, 6> J = g.photometric_weight * Eigen::RowVector2d(gu, gv) * dpi * dq;
      const double r = g.photometric_weight * res;
      Add(J.transpose(), r, &s);
      s.photometric_sq_sum += r * r;
      ++s.photometric_samples;
    }
  }
  return s;
}

}  // namespace holocap::reference
