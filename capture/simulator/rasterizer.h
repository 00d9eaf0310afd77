// Z-buffered triangle rasterisation into a pinhole camera: the simulator's renderer.
//
// The rasteriser is attribute-agnostic ("deferred"): per pixel it keeps the nearest triangle, its
// camera-frame depth z and the perspective-correct barycentrics of that pixel on the triangle, so
// depth, masks and colour are all computed afterwards from the same buffer.
//
// Conventions (those of core/camera_model.h): OpenCV camera frame (x right, y down, z forward),
// pixel centres at integer coordinates, so pixel (x, y) samples the ray through
// ((x - cx) / fx, (y - cy) / fy, 1). A pixel belongs to a triangle when its centre lies inside it
// or on its edge.
//
// Example usage:
//   RasterBuffer buffer;
//   buffer.Reset(640, 576);
//   Rasterize(vertices_cam, mesh.triangles, PinholeIntrinsics::Of(camera), {}, &buffer);
//   float z = buffer.z_at(320, 288);    // +inf when no triangle covers the pixel
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "core/camera_model.h"
#include "core/image.h"
#include "core/se3.h"

namespace holocap::capture {

// The pinhole part of a camera model (distortion is applied afterwards by RemapToDistorted).
struct PinholeIntrinsics {
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  static PinholeIntrinsics Of(const CameraModel& camera) {
    return {camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy};
  }
  // Unit-less ray direction of pixel (x, y): ((x - cx) / fx, (y - cy) / fy, 1).
  Eigen::Vector3f Ray(int x, int y) const {
    return {static_cast<float>((x - cx) / fx), static_cast<float>((y - cy) / fy), 1.0f};
  }
};

// Per-pixel output of Rasterize, row-major `width * height` arrays.
struct RasterBuffer {
  static constexpr float kEmpty = std::numeric_limits<float>::infinity();

  int width = 0;
  int height = 0;
  std::vector<float> z;            // camera-frame depth along the optical axis, metres; kEmpty
  std::vector<int32_t> triangle;   // index of the nearest triangle; -1 = empty
  std::vector<float> b1, b2;       // perspective-correct barycentrics of the triangle's vertices
                                   // 1 and 2 at the pixel centre (vertex 0 gets 1 - b1 - b2)

  // Resizes to `width` x `height` and clears every pixel to empty (b1/b2 are left undefined).
  void Reset(int width, int height);
  size_t index(int x, int y) const { return static_cast<size_t>(y) * width + x; }
  float z_at(int x, int y) const { return z[index(x, y)]; }
  int32_t triangle_at(int x, int y) const { return triangle[index(x, y)]; }
};

struct RasterOptions {
  // Skip triangles whose front (counter-clockwise side) faces away from the camera centre.
  bool cull_back_faces = true;
  // Triangles with a vertex nearer than this (metres, camera z) are skipped whole rather than
  // clipped: in a studio they are out of every sensor's field of view (see README.md).
  double near_m = 0.05;
};

// Rasterises `triangles` over camera-frame `vertices_cam` (metres) into `buffer`, which must have
// been Reset() to the intrinsics' size; z-tests against what the buffer holds, so several calls
// composite. Triangle ids written are `index + triangle_id_offset`. Perspective-correct: depth is
// interpolated as 1/z, barycentrics as b_i/z_i, so a planar triangle's depth is exact up to
// rounding.
void Rasterize(std::span<const Eigen::Vector3f> vertices_cam, std::span<const Eigen::Vector3i> triangles,
               const PinholeIntrinsics& intrinsics, const RasterOptions& options, RasterBuffer* buffer,
               int32_t triangle_id_offset = 0);

// Transforms world vertices into the camera frame: p_cam = cam_T_world * p_world (float output).
void TransformVertices(std::span<const Eigen::Vector3f> vertices_world, const Transform& cam_T_world,
                       std::vector<Eigen::Vector3f>* vertices_cam);

// Convenience: the depth (metres, camera z; 0 where empty) of `mesh` seen by a pinhole `camera`
// placed at `world_T_cam`. Distortion in `camera` is applied with RemapToDistorted.
Image<float> RenderDepth(std::span<const Eigen::Vector3f> vertices_world,
                         std::span<const Eigen::Vector3i> triangles, const CameraModel& camera,
                         const Transform& world_T_cam, const RasterOptions& options = {});

// For a camera with lens distortion, built once per camera: per distorted pixel, its ray (the
// undistorted normalised coordinates (x, y) of Undistort, the ray being (x, y, 1)) and the index of
// the nearest pixel of the undistorted pinhole render with the same fx, fy, cx, cy (-1 when that
// falls outside it).
struct DistortionLookup {
  std::vector<int32_t> nearest;
  std::vector<Eigen::Vector2f> ray_xy;
  bool empty() const { return nearest.empty(); }
};
DistortionLookup BuildDistortionLookup(const CameraModel& camera);
// Resamples a pinhole render into the distorted image through `lookup`. The surface is the one the
// nearest pinhole pixel saw (so depth is never interpolated across edges), hit exactly along the
// distorted pixel's own ray: z and barycentrics are recomputed by intersecting that ray with the
// pixel's triangle (`vertices_cam`, `triangles`, ids as Rasterize wrote them, less
// `triangle_id_offset`), and clamped onto the triangle where the ray passes just outside it. With
// the nearest pixel's values alone the image content would move by up to half a pixel, unevenly:
// 0.3 px RMS on rendered calibration corners. `out` gets the same size as `pinhole`.
void RemapToDistorted(const RasterBuffer& pinhole, const DistortionLookup& lookup,
                      std::span<const Eigen::Vector3f> vertices_cam, std::span<const Eigen::Vector3i> triangles,
                      RasterBuffer* out, int32_t triangle_id_offset = 0);
}  // namespace holocap::capture
