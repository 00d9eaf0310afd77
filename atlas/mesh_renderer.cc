// RenderMeshColor and MaskedPsnr: see mesh_renderer.h.
#include "atlas/mesh_renderer.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "capture/simulator/rasterizer.h"

namespace holocap::atlas {
namespace {

Eigen::Vector3f SampleBilinear(const ColorImage& tex, const Eigen::Vector2f& uv) {
  const float x = std::clamp(uv.x() * tex.width() - 0.5f, 0.0f, static_cast<float>(tex.width() - 1));
  const float y = std::clamp(uv.y() * tex.height() - 0.5f, 0.0f, static_cast<float>(tex.height() - 1));
  const int x0 = std::min(static_cast<int>(x), tex.width() - 1), y0 = std::min(static_cast<int>(y), tex.height() - 1);
  const int x1 = std::min(x0 + 1, tex.width() - 1), y1 = std::min(y0 + 1, tex.height() - 1);
  const float ax = x - x0, ay = y - y0;
  auto f = [&](int xx, int yy) {
    const Rgb8& c = tex.at(xx, yy);
    return Eigen::Vector3f(c.r, c.g, c.b);
  };
  return (1 - ay) * ((1 - ax) * f(x0, y0) + ax * f(x1, y0)) + ay * ((1 - ax) * f(x0, y1) + ax * f(x1, y1));
}

Rgb8 ToRgb8(const Eigen::Vector3f& c) {
  auto q = [](float v) { return static_cast<uint8_t>(std::clamp(v + 0.5f, 0.0f, 255.0f)); };
  return Rgb8{q(c.x()), q(c.y()), q(c.z())};
}

}  // namespace

Status RenderMeshColor(const TriangleMesh& mesh, const CameraModel& camera, const Transform& world_T_camera,
                       MeshColorSource source, ColorImage* color, Mask* covered) {
  return RenderMeshColor(mesh, camera, world_T_camera, source, RenderOptions{}, color, covered);
}

Status RenderMeshColor(const TriangleMesh& mesh, const CameraModel& camera, const Transform& world_T_camera,
                       MeshColorSource source, const RenderOptions& options, ColorImage* color, Mask* covered) {
  return source == MeshColorSource::kTexture
             ? RenderMeshColors(mesh, camera, world_T_camera, options, nullptr, color, covered)
             : RenderMeshColors(mesh, camera, world_T_camera, options, color, nullptr, covered);
}

Status RenderMeshColors(const TriangleMesh& mesh, const CameraModel& camera, const Transform& world_T_camera,
                        const RenderOptions& options, ColorImage* vertex_color, ColorImage* texture_color,
                        Mask* covered) {
  if (mesh.triangles.empty()) return InvalidArgumentError("RenderMeshColor: the mesh has no triangles");
  if (covered == nullptr || (vertex_color == nullptr && texture_color == nullptr))
    return InvalidArgumentError("RenderMeshColors: pass `covered` and at least one image");
  if (texture_color != nullptr && !mesh.textured())
    return InvalidArgumentError("RenderMeshColor: texture colour asked of a mesh without a texture and corner UVs");
  if (!camera.distortion.IsNone())
    return InvalidArgumentError("RenderMeshColor: the camera must be distortion-free (undistort the reference image)");
  const int s = options.supersample;
  if (s < 1 || s > 15 || s % 2 == 0)
    return InvalidArgumentError(
        fmt::format("RenderMeshColor: supersample must be odd and in 1..15 (got {}), so that one sub-sample sits on "
                    "the pixel centre",
                    s));
  std::vector<Eigen::Vector3f> cam;
  capture::TransformVertices(mesh.vertices, world_T_camera.inverse(), &cam);
  const capture::PinholeIntrinsics k = capture::PinholeIntrinsics::Of(camera);
  // The s× finer grid: pixel centres at integers in both, so sub-sample X of pixel x is
  // X = s x + j (j = 0 … s − 1) and sub-sample s x + (s − 1) / 2 is the pixel centre.
  capture::PinholeIntrinsics fine = k;
  fine.width = k.width * s;
  fine.height = k.height * s;
  fine.fx = k.fx * s;
  fine.fy = k.fy * s;
  fine.cx = k.cx * s + (s - 1) / 2.0;
  fine.cy = k.cy * s + (s - 1) / 2.0;
  capture::RasterBuffer buffer;
  buffer.Reset(fine.width, fine.height);
  capture::Rasterize(cam, mesh.triangles, fine, {.cull_back_faces = false}, &buffer);
  if (vertex_color) *vertex_color = ColorImage(k.width, k.height);
  if (texture_color) *texture_color = ColorImage(k.width, k.height);
  *covered = Mask(k.width, k.height, 0);
  const bool vcolors = mesh.colors.size() == mesh.vertices.size();
  // Both colours of sub-sample (X, Y); false where it hits no triangle.
  auto shade = [&](int X, int Y, Eigen::Vector3f* vc, Eigen::Vector3f* tc) {
    const size_t i = buffer.index(X, Y);
    const int32_t t = buffer.triangle[i];
    if (t < 0) return false;
    const float b1 = buffer.b1[i], b2 = buffer.b2[i], b0 = 1.0f - b1 - b2;
    if (texture_color) {
      const Eigen::Vector2f uv =
          b0 * mesh.corner_uvs[3 * t] + b1 * mesh.corner_uvs[3 * t + 1] + b2 * mesh.corner_uvs[3 * t + 2];
      *tc = SampleBilinear(mesh.texture, uv);
    }
    if (vertex_color) {
      *vc = Eigen::Vector3f(128, 128, 128);
      if (vcolors) {
        const Eigen::Vector3i& f = mesh.triangles[t];
        auto v = [&](int j) {
          const Rgb8& q = mesh.colors[f[j]];
          return Eigen::Vector3f(q.r, q.g, q.b);
        };
        *vc = b0 * v(0) + b1 * v(1) + b2 * v(2);
      }
    }
    return true;
  };
  const int centre = (s - 1) / 2;
  for (int y = 0; y < k.height; ++y) {
    for (int x = 0; x < k.width; ++x) {
      // Coverage: the pixel centre's sub-sample, as with one sample per pixel.
      if (buffer.triangle[buffer.index(s * x + centre, s * y + centre)] < 0) continue;
      Eigen::Vector3f vc = Eigen::Vector3f::Zero(), tc = Eigen::Vector3f::Zero();
      Eigen::Vector3f vsum = Eigen::Vector3f::Zero(), tsum = Eigen::Vector3f::Zero();
      int n = 0;
      for (int j = 0; j < s; ++j)
        for (int i = 0; i < s; ++i)
          if (shade(s * x + i, s * y + j, &vc, &tc)) {
            vsum += vc;
            tsum += tc;
            ++n;
          }
      if (vertex_color) vertex_color->at(x, y) = ToRgb8(vsum / static_cast<float>(n));
      if (texture_color) texture_color->at(x, y) = ToRgb8(tsum / static_cast<float>(n));
      covered->at(x, y) = 255;
    }
  }
  return OkStatus();
}

Result<PsnrResult> MaskedPsnr(const ColorImage& a, const ColorImage& b, const Mask& where) {
  if (a.width() != b.width() || a.height() != b.height() || where.width() != a.width() || where.height() != a.height())
    return InvalidArgumentError(fmt::format("MaskedPsnr: sizes differ ({}x{}, {}x{}, mask {}x{})", a.width(), a.height(),
                                            b.width(), b.height(), where.width(), where.height()));
  double sum = 0;
  int64_t n = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (where.data()[i] == 0) continue;
    const Rgb8 &p = a.data()[i], &q = b.data()[i];
    const double dr = p.r - q.r, dg = p.g - q.g, db = p.b - q.b;
    sum += dr * dr + dg * dg + db * db;
    ++n;
  }
  if (n == 0) return InvalidArgumentError("MaskedPsnr: no pixel to compare (the mask is empty)");
  PsnrResult r;
  r.pixels = n;
  r.mse = sum / (3.0 * n);
  r.psnr_db = r.mse > 0 ? 10.0 * std::log10(255.0 * 255.0 / r.mse) : std::numeric_limits<double>::infinity();
  return r;
}

}  // namespace holocap::atlas
