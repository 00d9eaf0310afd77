#include "capture/simulator/rasterizer.h"

#include <algorithm>
#include <cmath>

namespace holocap::capture {

void RasterBuffer::Reset(int w, int h) {
  width = w;
  height = h;
  const size_t n = static_cast<size_t>(w) * h;
  z.assign(n, kEmpty);
  triangle.assign(n, -1);
  b1.resize(n);
  b2.resize(n);
}

void TransformVertices(std::span<const Eigen::Vector3f> vertices_world, const Transform& cam_T_world,
                       std::vector<Eigen::Vector3f>* vertices_cam) {
  const Eigen::Matrix3f r = cam_T_world.linear().cast<float>();
  const Eigen::Vector3f t = cam_T_world.translation().cast<float>();
  vertices_cam->resize(vertices_world.size());
  for (size_t i = 0; i < vertices_world.size(); ++i) (*vertices_cam)[i] = r * vertices_world[i] + t;
}

void Rasterize(std::span<const Eigen::Vector3f> vertices_cam, std::span<const Eigen::Vector3i> triangles,
               const PinholeIntrinsics& k, const RasterOptions& options, RasterBuffer* buffer,
               int32_t triangle_id_offset) {
  const int width = buffer->width, height = buffer->height;
  float* zbuf = buffer->z.data();
  int32_t* tbuf = buffer->triangle.data();
  float* b1buf = buffer->b1.data();
  float* b2buf = buffer->b2.data();
  const double near_m = options.near_m;

  for (size_t t = 0; t < triangles.size(); ++t) {
    const Eigen::Vector3i& tri = triangles[t];
    const Eigen::Vector3f& p0 = vertices_cam[tri[0]];
    const Eigen::Vector3f& p1 = vertices_cam[tri[1]];
    const Eigen::Vector3f& p2 = vertices_cam[tri[2]];
    if (p0.z() < near_m || p1.z() < near_m || p2.z() < near_m) continue;
    // Screen positions and inverse depths.
    const double w0 = 1.0 / p0.z(), w1 = 1.0 / p1.z(), w2 = 1.0 / p2.z();
    const double x0 = k.fx * p0.x() * w0 + k.cx, y0 = k.fy * p0.y() * w0 + k.cy;
    const double x1 = k.fx * p1.x() * w1 + k.cx, y1 = k.fy * p1.y() * w1 + k.cy;
    const double x2 = k.fx * p2.x() * w2 + k.cx, y2 = k.fy * p2.y() * w2 + k.cy;
    // Twice the signed screen area. With y down, a triangle that is counter-clockwise seen from
    // the camera (its front faces the camera) has a negative area.
    double area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0);
    if (area == 0.0) continue;
    if (area > 0.0 && options.cull_back_faces) continue;
    const int xmin = std::max(0, static_cast<int>(std::ceil(std::min({x0, x1, x2}))));
    const int xmax = std::min(width - 1, static_cast<int>(std::floor(std::max({x0, x1, x2}))));
    const int ymin = std::max(0, static_cast<int>(std::ceil(std::min({y0, y1, y2}))));
    const int ymax = std::min(height - 1, static_cast<int>(std::floor(std::max({y0, y1, y2}))));
    if (xmin > xmax || ymin > ymax) continue;
    // Edge functions e_i(x, y) = a_i x + b_i y + c_i, the (signed, area-scaled) barycentric of
    // vertex i; normalised by 1/area so that e0 + e1 + e2 = 1 inside.
    const double inv_area = 1.0 / area;
    const double a0 = (y1 - y2) * inv_area, bb0 = (x2 - x1) * inv_area, c0 = (x1 * y2 - x2 * y1) * inv_area;
    const double a1 = (y2 - y0) * inv_area, bb1 = (x0 - x2) * inv_area, c1 = (x2 * y0 - x0 * y2) * inv_area;
    const double a2 = (y0 - y1) * inv_area, bb2 = (x1 - x0) * inv_area, c2 = (x0 * y1 - x1 * y0) * inv_area;
    const int32_t id = static_cast<int32_t>(t) + triangle_id_offset;
    for (int y = ymin; y <= ymax; ++y) {
      double l0 = a0 * xmin + bb0 * y + c0;
      double l1 = a1 * xmin + bb1 * y + c1;
      double l2 = a2 * xmin + bb2 * y + c2;
      const size_t row = static_cast<size_t>(y) * width;
      for (int x = xmin; x <= xmax; ++x, l0 += a0, l1 += a1, l2 += a2) {
        // A small tolerance keeps pixels on shared edges from falling between two triangles.
        if (l0 < -1e-9 || l1 < -1e-9 || l2 < -1e-9) continue;
        const double inv_z = l0 * w0 + l1 * w1 + l2 * w2;
        const size_t i = row + x;
        // Depth test on 1/z first: no division for pixels that lose.
        if (!(inv_z * zbuf[i] > 1.0)) continue;
        const float z = static_cast<float>(1.0 / inv_z);
        if (!(z < zbuf[i])) continue;
        zbuf[i] = z;
        tbuf[i] = id;
        const double z_exact = 1.0 / inv_z;  // the compiler shares this with z's division
        b1buf[i] = static_cast<float>(l1 * w1 * z_exact);
        b2buf[i] = static_cast<float>(l2 * w2 * z_exact);
      }
    }
  }
}

DistortionLookup BuildDistortionLookup(const CameraModel& camera) {
  DistortionLookup lookup;
  const size_t n = static_cast<size_t>(camera.width) * camera.height;
  lookup.nearest.assign(n, -1);
  lookup.ray_xy.resize(n);
  for (int y = 0; y < camera.height; ++y) {
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector2d xy = camera.Undistort({(x - camera.cx) / camera.fx, (y - camera.cy) / camera.fy});
      const size_t i = static_cast<size_t>(y) * camera.width + x;
      lookup.ray_xy[i] = xy.cast<float>();
      const long u = std::lround(camera.fx * xy.x() + camera.cx);
      const long v = std::lround(camera.fy * xy.y() + camera.cy);
      if (u >= 0 && v >= 0 && u < camera.width && v < camera.height)
        lookup.nearest[i] = static_cast<int32_t>(v * camera.width + u);
    }
  }
  return lookup;
}

void RemapToDistorted(const RasterBuffer& pinhole, const DistortionLookup& lookup,
                      std::span<const Eigen::Vector3f> vertices_cam, std::span<const Eigen::Vector3i> triangles,
                      RasterBuffer* out, int32_t triangle_id_offset) {
  out->Reset(pinhole.width, pinhole.height);
  for (size_t i = 0; i < lookup.nearest.size(); ++i) {
    const int32_t src = lookup.nearest[i];
    if (src < 0) continue;
    const int32_t id = pinhole.triangle[src];
    out->z[i] = pinhole.z[src];
    out->triangle[i] = id;
    out->b1[i] = pinhole.b1[src];
    out->b2[i] = pinhole.b2[src];
    if (id < 0) continue;
    const size_t t = static_cast<size_t>(id - triangle_id_offset);
    if (t >= triangles.size()) continue;
    // Möller–Trumbore from the camera centre along d = (x, y, 1): p0 + b1 e1 + b2 e2 = z d.
    const Eigen::Vector3i& tri = triangles[t];
    const Eigen::Vector3d p0 = vertices_cam[tri[0]].cast<double>(), p1 = vertices_cam[tri[1]].cast<double>(),
                          p2 = vertices_cam[tri[2]].cast<double>();
    const Eigen::Vector3d d(lookup.ray_xy[i].x(), lookup.ray_xy[i].y(), 1.0);
    const Eigen::Vector3d e1 = p1 - p0, e2 = p2 - p0, pv = d.cross(e2);
    const double det = e1.dot(pv);
    if (!(std::abs(det) > 1e-18)) continue;  // seen edge-on: keep the nearest pixel's values
    const Eigen::Vector3d tv = -p0, qv = tv.cross(e1);
    double b1 = tv.dot(pv) / det, b2 = d.dot(qv) / det;
    double z = e2.dot(qv) / det;
    if (b1 < 0 || b2 < 0 || b1 + b2 > 1) {
      // The ray passes just beside the triangle (the exact hit is a neighbour's): the nearest
      // point of this triangle, in barycentrics.
      b1 = std::max(0.0, b1);
      b2 = std::max(0.0, b2);
      const double sum = b1 + b2;
      if (sum > 1) b1 /= sum, b2 /= sum;
      z = (1 - b1 - b2) * p0.z() + b1 * p1.z() + b2 * p2.z();
    }
    if (!(z > 0)) continue;
    out->z[i] = static_cast<float>(z);
    out->b1[i] = static_cast<float>(b1);
    out->b2[i] = static_cast<float>(b2);
  }
}

Image<float> RenderDepth(std::span<const Eigen::Vector3f> vertices_world,
                         std::span<const Eigen::Vector3i> triangles, const CameraModel& camera,
                         const Transform& world_T_cam, const RasterOptions& options) {
  std::vector<Eigen::Vector3f> cam;
  TransformVertices(vertices_world, world_T_cam.inverse(), &cam);
  RasterBuffer buffer;
  buffer.Reset(camera.width, camera.height);
  Rasterize(cam, triangles, PinholeIntrinsics::Of(camera), options, &buffer);
  if (!camera.distortion.IsNone()) {
    RasterBuffer distorted;
    RemapToDistorted(buffer, BuildDistortionLookup(camera), cam, triangles, &distorted);
    buffer = std::move(distorted);
  }
  Image<float> depth(camera.width, camera.height, 0.0f);
  for (size_t i = 0; i < buffer.z.size(); ++i)
    if (buffer.triangle[i] >= 0) depth.data()[i] = buffer.z[i];
  return depth;
}

}  // namespace holocap::capture
