#include "capture/simulator/surface_visibility.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "capture/simulator/rasterizer.h"

namespace holocap::capture {

Status SurfaceVisibilityOptions::Validate() const {
  if (!(max_incidence_deg > 0 && max_incidence_deg <= 90))
    return InvalidArgumentError(
        fmt::format("visibility: max_incidence_deg = {}: must be in (0, 90] degrees", max_incidence_deg));
  if (!(depth_tolerance_m >= 0 && std::isfinite(depth_tolerance_m)))
    return InvalidArgumentError(
        fmt::format("visibility: depth_tolerance_m = {}: must be a finite distance >= 0", depth_tolerance_m));
  return OkStatus();
}

Result<std::vector<uint8_t>> CountObservingCameras(const calib::Rig& rig, const TriangleMesh& mesh,
                                                   std::span<const Eigen::Vector3d> points,
                                                   std::span<const int> triangles,
                                                   const SurfaceVisibilityOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (points.size() != triangles.size())
    return InvalidArgumentError(fmt::format("visibility: {} points but {} triangle indices: one per point",
                                            points.size(), triangles.size()));
  if (mesh.triangles.empty()) return InvalidArgumentError("visibility: the mesh has no triangles");
  const int nt = static_cast<int>(mesh.triangles.size());
  for (size_t i = 0; i < triangles.size(); ++i)
    if (triangles[i] < 0 || triangles[i] >= nt)
      return InvalidArgumentError(
          fmt::format("visibility: triangles[{}] = {}: the mesh has {} triangles", i, triangles[i], nt));

  // Unit face normals (front = counter-clockwise, the rasteriser's convention).
  std::vector<Eigen::Vector3d> normal(mesh.triangles.size());
  for (size_t f = 0; f < mesh.triangles.size(); ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(), b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    const Eigen::Vector3d n = (b - a).cross(c - a);
    normal[f] = n.norm() > 0 ? Eigen::Vector3d(n.normalized()) : Eigen::Vector3d::Zero();
  }
  const double cos_max = std::cos(options.max_incidence_deg * M_PI / 180.0);

  std::vector<uint8_t> count(points.size(), 0);
  std::vector<Eigen::Vector3f> vertices_cam;
  RasterBuffer buffer;
  for (const calib::Sensor& sensor : rig.sensors) {
    const PinholeIntrinsics k = PinholeIntrinsics::Of(sensor.depth);
    if (k.width <= 0 || k.height <= 0) continue;
    const Transform cam_T_world = sensor.world_T_depth.inverse();
    TransformVertices(mesh.vertices, cam_T_world, &vertices_cam);
    buffer.Reset(k.width, k.height);
    Rasterize(vertices_cam, mesh.triangles, k, {}, &buffer);
    const Eigen::Vector3d centre = sensor.world_T_depth.translation();
    for (size_t i = 0; i < points.size(); ++i) {
      const Eigen::Vector3d p = cam_T_world * points[i];
      if (p.z() < sensor.min_depth_m || p.z() > sensor.max_depth_m) continue;
      const double u = k.fx * p.x() / p.z() + k.cx, v = k.fy * p.y() / p.z() + k.cy;
      const int x = static_cast<int>(std::lround(u)), y = static_cast<int>(std::lround(v));
      if (x < 0 || y < 0 || x >= k.width || y >= k.height) continue;
      const Eigen::Vector3d to_camera = (centre - points[i]).normalized();
      const double cos_incidence = normal[triangles[i]].dot(to_camera);
      if (cos_incidence < cos_max || cos_incidence <= 0) continue;
      const int32_t hit = buffer.triangle_at(x, y);
      if (hit < 0) continue;  // the pixel centre misses every front face (a sliver): not observed
      if (hit != triangles[i]) {
        // Another triangle at that pixel: observed when it is (nearly) the same depth, i.e. a
        // neighbour of t on the same surface, allowing for t's slope over one pixel.
        const double footprint = p.z() / std::min(k.fx, k.fy);
        const double tan_incidence = std::sqrt(std::max(0.0, 1 - cos_incidence * cos_incidence)) / cos_incidence;
        const double slack = options.depth_tolerance_m + 2 * footprint * tan_incidence;
        if (buffer.z_at(x, y) < p.z() - slack) continue;  // occluded
      }
      if (count[i] < 255) ++count[i];
    }
  }
  return count;
}

}  // namespace holocap::capture
