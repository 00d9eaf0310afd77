#include "reference/build_views_reference.h"

#include <cmath>
#include <limits>

namespace holocap::reference {
namespace {

size_t Index(int u, int v, int width) { return static_cast<size_t>(v) * width + u; }

Eigen::Vector3d Unproject(const PinholeK& k, double u, double v, double z) {
  return Eigen::Vector3d((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
}

// One tangent of the normal, or false when the rule gives none.
bool Tangent(const std::vector<double>& d, const PinholeK& k, int width, int height, int u, int v, int du, int dv,
             double central_max_m, double one_sided_max_m, Eigen::Vector3d* t) {
  const auto depth_at = [&](int uu, int vv) {
    return uu >= 0 && vv >= 0 && uu < width && vv < height ? d[Index(uu, vv, width)] : 0.0;
  };
  const double dc = depth_at(u, v);
  const double dm = depth_at(u - du, v - dv);
  const double dp = depth_at(u + du, v + dv);
  const Eigen::Vector3d pc = Unproject(k, u, v, dc);
  const Eigen::Vector3d pm = Unproject(k, u - du, v - dv, dm);
  const Eigen::Vector3d pp = Unproject(k, u + du, v + dv, dp);
  if (dm > 0 && dp > 0 && std::abs(dm - dp) < central_max_m) {
    *t = pp - pm;
    return true;
  }
  const double inf = std::numeric_limits<double>::infinity();
  const double ep = dp > 0 ? std::abs(dp - dc) : inf;
  const double em = dm > 0 ? std::abs(dc - dm) : inf;
  if (ep <= em) {
    if (!(ep < one_sided_max_m)) return false;
    *t = pp - pc;
    return true;
  }
  if (!(em < one_sided_max_m)) return false;
  *t = pc - pm;
  return true;
}

}  // namespace

std::vector<double> BilateralFilter(const DepthImage& depth, double min_m, double max_m, int radius,
                                    double sigma_range_m, double sigma_space_px, double max_delta_m) {
  const int w = depth.width(), h = depth.height();
  const auto metres = [&](int u, int v) {
    const uint16_t c = depth.counts.at(u, v);
    const double z = c * depth.unit_m;
    return c != 0 && z >= min_m && z <= max_m ? z : 0.0;
  };
  std::vector<double> out(static_cast<size_t>(w) * h, 0.0);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const double dp = metres(u, v);
      if (dp == 0) continue;
      double sum_w = 0, sum_wd = 0;
      for (int dv = -radius; dv <= radius; ++dv) {
        for (int du = -radius; du <= radius; ++du) {
          if (!depth.counts.InBounds(u + du, v + dv)) continue;
          const double dq = metres(u + du, v + dv);
          // Δd = Δcount · unit (exact in counts, as the sensor measures it).
          const int delta_counts = depth.counts.at(u + du, v + dv) - depth.counts.at(u, v);
          if (dq == 0 || std::abs(delta_counts) * depth.unit_m > max_delta_m) continue;
          const double weight = std::exp(-(dq - dp) * (dq - dp) / (sigma_range_m * sigma_range_m) -
                                         (du * du + dv * dv) / (sigma_space_px * sigma_space_px));
          sum_w += weight;
          sum_wd += weight * dq;
        }
      }
      out[Index(u, v, w)] = sum_wd / sum_w;
    }
  }
  return out;
}

Maps DepthToMaps(const std::vector<double>& depth_m, int width, int height, const PinholeK& k,
                 double central_max_m, double one_sided_max_m) {
  const size_t n = static_cast<size_t>(width) * height;
  Maps m{std::vector<Eigen::Vector3d>(n, Eigen::Vector3d::Zero()),
         std::vector<Eigen::Vector3d>(n, Eigen::Vector3d::Zero()), std::vector<bool>(n, false),
         std::vector<bool>(n, false)};
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const size_t i = Index(u, v, width);
      if (!(depth_m[i] > 0)) continue;
      m.vertex[i] = Unproject(k, u, v, depth_m[i]);
      m.vertex_valid[i] = true;
      Eigen::Vector3d tx, ty;
      if (!Tangent(depth_m, k, width, height, u, v, 1, 0, central_max_m, one_sided_max_m, &tx) ||
          !Tangent(depth_m, k, width, height, u, v, 0, 1, central_max_m, one_sided_max_m, &ty))
        continue;
      Eigen::Vector3d n3 = tx.cross(ty);
      if (!(n3.norm() > 0)) continue;
      n3.normalize();
      if (n3.dot(m.vertex[i]) > 0) n3 = -n3;
      m.normal[i] = n3;
      m.normal_valid[i] = true;
    }
  }
  return m;
}

PinholeK HalveIntrinsics(const PinholeK& k) {
  return {k.fx / 2, k.fy / 2, (k.cx + 0.5) / 2 - 0.5, (k.cy + 0.5) / 2 - 0.5};
}

std::vector<double> PyramidDown(const std::vector<double>& fine_m, int width, int height, double max_delta_m) {
  const int cw = width / 2, ch = height / 2;
  std::vector<double> out(static_cast<size_t>(cw) * ch, 0.0);
  for (int v = 0; v < ch; ++v) {
    for (int u = 0; u < cw; ++u) {
      double block[4];
      int b = 0;
      for (int dv = 0; dv < 2; ++dv)
        for (int du = 0; du < 2; ++du) block[b++] = fine_m[Index(2 * u + du, 2 * v + dv, width)];
      double nearest = std::numeric_limits<double>::infinity();
      for (double d : block)
        if (d > 0) nearest = std::min(nearest, d);
      double sum = 0;
      int count = 0;
      for (double d : block) {
        if (d > 0 && d - nearest <= max_delta_m) {
          sum += d;
          ++count;
        }
      }
      if (count > 0) out[Index(u, v, cw)] = sum / count;
    }
  }
  return out;
}

std::vector<uint32_t> RegisterColor(const std::vector<double>& depth_m, int width, int height, const PinholeK& k,
                                    const ColorImage& rgb, const PinholeK& color_k,
                                    const Eigen::Isometry3d& color_T_depth) {
  std::vector<uint32_t> out(static_cast<size_t>(width) * height, 0u);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const size_t i = Index(u, v, width);
      if (!(depth_m[i] > 0)) continue;
      const Eigen::Vector3d q = color_T_depth * Unproject(k, u, v, depth_m[i]);
      if (!(q.z() > 0)) continue;
      const int cu = static_cast<int>(std::floor(color_k.fx * q.x() / q.z() + color_k.cx + 0.5));
      const int cv = static_cast<int>(std::floor(color_k.fy * q.y() / q.z() + color_k.cy + 0.5));
      if (!rgb.InBounds(cu, cv)) continue;
      const Rgb8 c = rgb.at(cu, cv);
      out[i] = 0xFF000000u | (uint32_t{c.b} << 16) | (uint32_t{c.g} << 8) | uint32_t{c.r};
    }
  }
  return out;
}

std::vector<double> ColorToIntensity(const std::vector<uint32_t>& color) {
  std::vector<double> out(color.size(), 0.0);
  for (size_t i = 0; i < color.size(); ++i) {
    const uint32_t c = color[i];
    if ((c >> 24) == 0) continue;
    const double r = c & 0xFF, g = (c >> 8) & 0xFF, b = (c >> 16) & 0xFF;
    out[i] = (0.299 * r + 0.587 * g + 0.114 * b) / 255.0;
  }
  return out;
}

std::vector<double> PyramidDownIntensity(const std::vector<double>& fine, int width, int height,
                                         const std::vector<double>& coarse_depth_m) {
  const int cw = width / 2, ch = height / 2;
  std::vector<double> out(static_cast<size_t>(cw) * ch, 0.0);
  for (int v = 0; v < ch; ++v) {
    for (int u = 0; u < cw; ++u) {
      if (!(coarse_depth_m[Index(u, v, cw)] > 0)) continue;
      double sum = 0;
      int count = 0;
      for (int dv = 0; dv < 2; ++dv) {
        for (int du = 0; du < 2; ++du) {
          const double s = fine[Index(2 * u + du, 2 * v + dv, width)];
          if (s > 0) {
            sum += s;
            ++count;
          }
        }
      }
      if (count > 0) out[Index(u, v, cw)] = sum / count;
    }
  }
  return out;
}

std::vector<Eigen::Vector2d> IntensityGradient(const std::vector<double>& intensity, int width, int height) {
  std::vector<Eigen::Vector2d> out(intensity.size(), Eigen::Vector2d::Zero());
  const auto at = [&](int u, int v) {
    return u >= 0 && v >= 0 && u < width && v < height ? intensity[Index(u, v, width)] : 0.0;
  };
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      if (!(at(u, v) > 0)) continue;
      if (at(u - 1, v) > 0 && at(u + 1, v) > 0) out[Index(u, v, width)].x() = (at(u + 1, v) - at(u - 1, v)) / 2;
      if (at(u, v - 1) > 0 && at(u, v + 1) > 0) out[Index(u, v, width)].y() = (at(u, v + 1) - at(u, v - 1)) / 2;
    }
  }
  return out;
}

}  // namespace holocap::reference
