#include "core/mesh_sampling.h"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>

namespace holocap {

std::vector<double> TriangleAreas(const TriangleMesh& mesh) {
  std::vector<double> areas(mesh.triangles.size(), 0.0);
  for (size_t f = 0; f < mesh.triangles.size(); ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>();
    const Eigen::Vector3d b = mesh.vertices[t[1]].cast<double>();
    const Eigen::Vector3d c = mesh.vertices[t[2]].cast<double>();
    areas[f] = 0.5 * (b - a).cross(c - a).norm();
  }
  return areas;
}

Result<MeshSamples> SampleMeshSurface(const TriangleMesh& mesh, const MeshSamplingOptions& options) {
  if (options.num_samples <= 0)
    return InvalidArgumentError(fmt::format("mesh sampling: num_samples is {}; it must be positive", options.num_samples));
  if (mesh.triangles.empty()) return InvalidArgumentError("mesh sampling: the mesh has no triangles");
  const int nv = static_cast<int>(mesh.vertices.size());
  for (size_t f = 0; f < mesh.triangles.size(); ++f)
    for (int k = 0; k < 3; ++k)
      if (mesh.triangles[f][k] < 0 || mesh.triangles[f][k] >= nv)
        return InvalidArgumentError(fmt::format("mesh sampling: triangle {} has vertex index {} out of range [0, {})",
                                                f, mesh.triangles[f][k], nv));
  const std::vector<double> areas = TriangleAreas(mesh);
  std::vector<double> cdf(areas.size());
  double total = 0;
  for (size_t f = 0; f < areas.size(); ++f) cdf[f] = (total += areas[f]);
  if (!(total > 0) || !std::isfinite(total))
    return InvalidArgumentError(fmt::format("mesh sampling: total surface area is {} (all triangles degenerate?)", total));

  std::mt19937_64 prng(options.seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  MeshSamples out;
  out.points.reserve(options.num_samples);
  out.triangles.reserve(options.num_samples);
  for (int i = 0; i < options.num_samples; ++i) {
    const double target = uniform(prng) * total;
    // First triangle whose cumulative area exceeds the target; zero-area triangles repeat the
    // previous cumulative value, so upper_bound never lands on them.
    size_t f = std::upper_bound(cdf.begin(), cdf.end(), target) - cdf.begin();
    if (f >= cdf.size()) f = cdf.size() - 1;
    while (areas[f] == 0 && f > 0) --f;
    const Eigen::Vector3i& t = mesh.triangles[f];
    const double r1 = std::sqrt(uniform(prng));
    const double r2 = uniform(prng);
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>();
    const Eigen::Vector3d b = mesh.vertices[t[1]].cast<double>();
    const Eigen::Vector3d c = mesh.vertices[t[2]].cast<double>();
    out.points.push_back((1 - r1) * a + r1 * (1 - r2) * b + r1 * r2 * c);
    out.triangles.push_back(static_cast<int>(f));
  }
  return out;
}

}  // namespace holocap
