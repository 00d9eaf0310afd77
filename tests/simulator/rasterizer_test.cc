// The rasteriser against analytic scenes: a plane and a sphere at known distances.
#include "capture/simulator/rasterizer.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/support/test_env.h"

namespace holocap::capture {
namespace {

const CameraModel kCamera = CameraModel::Pinhole(160, 120, 150, 150, 80, 60);

// A grid of quads spanning [-s, s]^2 at z = d in the camera frame, facing the camera (-z).
void PlaneMesh(double d, double s, int n, std::vector<Eigen::Vector3f>* v, std::vector<Eigen::Vector3i>* t) {
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) v->emplace_back(-s + 2 * s * i / n, -s + 2 * s * j / n, d);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int a = j * (n + 1) + i, b = a + 1, c = a + n + 1, e = c + 1;
      // Counter-clockwise seen from the camera (from -z): with x right and y down that is
      // a -> c -> b in image terms.
      t->emplace_back(a, c, b);
      t->emplace_back(b, c, e);
    }
}

TEST(RasterizerTest, FrontoParallelPlaneDepthIsExact) {
  std::vector<Eigen::Vector3f> v;
  std::vector<Eigen::Vector3i> t;
  PlaneMesh(1.7, 3.0, 7, &v, &t);
  RasterBuffer buf;
  buf.Reset(kCamera.width, kCamera.height);
  Rasterize(v, t, PinholeIntrinsics::Of(kCamera), {}, &buf);
  for (int y = 0; y < kCamera.height; ++y)
    for (int x = 0; x < kCamera.width; ++x) {
      ASSERT_GE(buf.triangle_at(x, y), 0) << "hole at " << x << "," << y;
      ASSERT_NEAR(buf.z_at(x, y), 1.7, 1e-4);
    }
}

TEST(RasterizerTest, TiltedPlaneDepthAndBarycentricsArePerspectiveCorrect) {
  // Plane through (0, 0, 2) with normal n: z(x, y) along each pixel ray is d / (n . ray).
  const Eigen::Vector3d n = Eigen::Vector3d(0.5, -0.3, -1.0).normalized();
  const Eigen::Vector3d p0(0, 0, 2);
  // A 40 x 40 grid of that plane over 6 m x 6 m (small triangles, so that the near-plane rule
  // only drops triangles out of view).
  const Eigen::Vector3d u = n.cross(Eigen::Vector3d::UnitY()).normalized(), w = n.cross(u);
  std::vector<Eigen::Vector3f> v;
  std::vector<Eigen::Vector3i> t;
  const int g = 40;
  for (int j = 0; j <= g; ++j)
    for (int i = 0; i <= g; ++i) v.push_back((p0 + (-3 + 6.0 * i / g) * u + (-3 + 6.0 * j / g) * w).cast<float>());
  for (int j = 0; j < g; ++j)
    for (int i = 0; i < g; ++i) {
      const int a = j * (g + 1) + i;
      t.emplace_back(a, a + 1, a + g + 2);
      t.emplace_back(a, a + g + 2, a + g + 1);
    }
  RasterBuffer buf;
  buf.Reset(kCamera.width, kCamera.height);
  Rasterize(v, t, PinholeIntrinsics::Of(kCamera), {.cull_back_faces = false}, &buf);
  int covered = 0;
  for (int y = 0; y < kCamera.height; ++y)
    for (int x = 0; x < kCamera.width; ++x) {
      if (buf.triangle_at(x, y) < 0) continue;
      ++covered;
      const Eigen::Vector3d ray((x - kCamera.cx) / kCamera.fx, (y - kCamera.cy) / kCamera.fy, 1);
      const double z = n.dot(p0) / n.dot(ray);
      ASSERT_NEAR(buf.z_at(x, y), z, 1e-4) << x << "," << y;
      // The barycentric point must be the ray's intersection with the plane.
      const Eigen::Vector3i& tri = t[buf.triangle_at(x, y)];
      const float b1 = buf.b1[buf.index(x, y)], b2 = buf.b2[buf.index(x, y)];
      const Eigen::Vector3f p = (1 - b1 - b2) * v[tri[0]] + b1 * v[tri[1]] + b2 * v[tri[2]];
      ASSERT_LT((p.cast<double>() - z * ray).norm(), 1e-4);
    }
  EXPECT_GT(covered, 0.9 * kCamera.width * kCamera.height);
}

TEST(RasterizerTest, SphereDepthMatchesAnalyticRayIntersection) {
  // A finely tessellated UV sphere (chord error below 3e-5 m), centre (0.1, -0.05, 1.5), r 0.3.
  const Eigen::Vector3d c(0.1, -0.05, 1.5);
  const double r = 0.3;
  const int nu = 256, nv = 128;
  std::vector<Eigen::Vector3f> v;
  std::vector<Eigen::Vector3i> t;
  for (int j = 0; j <= nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const double th = M_PI * j / nv, ph = 2 * M_PI * i / nu;
      v.push_back((c + r * Eigen::Vector3d(std::sin(th) * std::cos(ph), std::cos(th), std::sin(th) * std::sin(ph))).cast<float>());
    }
  for (int j = 0; j < nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const int a = j * nu + i, b = j * nu + (i + 1) % nu, cc = a + nu, d = b + nu;
      t.emplace_back(a, b, d);
      t.emplace_back(a, d, cc);
    }
  RasterBuffer buf;
  buf.Reset(kCamera.width, kCamera.height);
  Rasterize(v, t, PinholeIntrinsics::Of(kCamera), {}, &buf);
  int checked = 0;
  for (int y = 0; y < kCamera.height; ++y)
    for (int x = 0; x < kCamera.width; ++x) {
      const Eigen::Vector3d ray((x - kCamera.cx) / kCamera.fx, (y - kCamera.cy) / kCamera.fy, 1);
      // Nearest root of |s ray - c|^2 = r^2.
      const double a = ray.squaredNorm(), b = -2 * ray.dot(c), cc = c.squaredNorm() - r * r;
      const double disc = b * b - 4 * a * cc;
      if (disc < 0) {
        EXPECT_LT(buf.triangle_at(x, y), 0) << "outside the sphere but covered at " << x << "," << y;
        continue;
      }
      const double s = (-b - std::sqrt(disc)) / (2 * a);
      const Eigen::Vector3d normal = (s * ray - c).normalized();
      // Away from the silhouette (grazing rays), where tessellation changes the outline.
      if (std::abs(normal.dot(ray.normalized())) < 0.5) continue;
      ASSERT_GE(buf.triangle_at(x, y), 0);
      ASSERT_NEAR(buf.z_at(x, y), s, 1e-4) << x << "," << y;
      ++checked;
    }
  EXPECT_GT(checked, 1000);
}

TEST(RasterizerTest, BackFacesAreCulledAndNearestSurfaceWins) {
  std::vector<Eigen::Vector3f> v;
  std::vector<Eigen::Vector3i> t;
  PlaneMesh(2.0, 3.0, 2, &v, &t);
  const size_t nt = t.size();
  PlaneMesh(1.0, 3.0, 2, &v, &t);
  for (size_t i = nt; i < t.size(); ++i) t[i] += Eigen::Vector3i::Constant(9);
  RasterBuffer buf;
  buf.Reset(kCamera.width, kCamera.height);
  Rasterize(v, t, PinholeIntrinsics::Of(kCamera), {}, &buf);
  EXPECT_NEAR(buf.z_at(80, 60), 1.0, 1e-6);
  EXPECT_GE(buf.triangle_at(80, 60), static_cast<int>(nt));
  // Flip the near plane's triangles: they face away now and are culled.
  for (size_t i = nt; i < t.size(); ++i) std::swap(t[i][1], t[i][2]);
  buf.Reset(kCamera.width, kCamera.height);
  Rasterize(v, t, PinholeIntrinsics::Of(kCamera), {}, &buf);
  EXPECT_NEAR(buf.z_at(80, 60), 2.0, 1e-6);
}

TEST(RasterizerTest, DistortedRenderSamplesTheUndistortedRay) {
  // A tilted plane seen through a distorted lens: the depth at distorted pixel (x, y) must be the
  // plane depth along the ray Undistort(x, y).
  const CameraModel cam = CameraModel::Pinhole(160, 120, 150, 150, 80, 60, Distortion::BrownConrady(-0.2, 0.05, 0.001, -0.001, 0));
  const Eigen::Vector3d n = Eigen::Vector3d(0.3, 0.2, -1.0).normalized(), p0(0, 0, 2);
  const Eigen::Vector3d u = n.cross(Eigen::Vector3d::UnitY()).normalized(), w = n.cross(u);
  std::vector<Eigen::Vector3f> v = {(p0 - 4 * u - 4 * w).cast<float>(), (p0 + 4 * u - 4 * w).cast<float>(),
                                    (p0 + 4 * u + 4 * w).cast<float>(), (p0 - 4 * u + 4 * w).cast<float>()};
  std::vector<Eigen::Vector3i> t = {{0, 1, 2}, {0, 2, 3}};
  const Image<float> depth = RenderDepth(v, t, cam, Transform::Identity(), {.cull_back_faces = false});
  int checked = 0;
  for (int y = 0; y < cam.height; y += 7)
    for (int x = 0; x < cam.width; x += 7) {
      if (depth.at(x, y) == 0) continue;
      const Eigen::Vector2d xy = cam.Undistort({(x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy});
      // The pixel's own ray, not that of the nearest pinhole pixel (up to half a pixel off).
      const Eigen::Vector3d ray(xy.x(), xy.y(), 1);
      EXPECT_NEAR(depth.at(x, y), n.dot(p0) / n.dot(ray), 2e-6);
      ++checked;
    }
  EXPECT_GT(checked, 300);
}

}  // namespace
}  // namespace holocap::capture
