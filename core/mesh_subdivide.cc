// SubdivideMidpoints, AreaWeightedNormals: see mesh_subdivide.h.
#include "core/mesh_subdivide.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdint>
#include <unordered_map>

namespace holocap {

TriangleMesh SubdivideMidpoints(const TriangleMesh& mesh) {
  TriangleMesh out;
  out.vertices = mesh.vertices;
  if (mesh.colors.size() == mesh.vertices.size()) out.colors = mesh.colors;
  std::unordered_map<uint64_t, int> midpoint;
  midpoint.reserve(mesh.triangles.size() * 2);
  auto mid = [&](int a, int b) {
    const uint64_t key = (static_cast<uint64_t>(std::min(a, b)) << 32) | static_cast<uint32_t>(std::max(a, b));
    auto [it, inserted] = midpoint.try_emplace(key, static_cast<int>(out.vertices.size()));
    if (inserted) {
      out.vertices.push_back(0.5f * (mesh.vertices[a] + mesh.vertices[b]));
      if (!out.colors.empty()) out.colors.push_back(mesh.colors[a]);
    }
    return it->second;
  };
  out.triangles.reserve(4 * mesh.triangles.size());
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const int ab = mid(t[0], t[1]), bc = mid(t[1], t[2]), ca = mid(t[2], t[0]);
    out.triangles.emplace_back(t[0], ab, ca);
    out.triangles.emplace_back(ab, t[1], bc);
    out.triangles.emplace_back(ca, bc, t[2]);
    out.triangles.emplace_back(ab, bc, ca);
  }
  return out;
}

std::vector<Eigen::Vector3f> AreaWeightedNormals(const TriangleMesh& mesh) {
  std::vector<Eigen::Vector3f> n(mesh.vertices.size(), Eigen::Vector3f::Zero());
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3f a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    const Eigen::Vector3f area_n = (b - a).cross(c - a);
    for (int k = 0; k < 3; ++k) n[t[k]] += area_n;
  }
  for (Eigen::Vector3f& x : n) x = x.squaredNorm() > 0 ? x.normalized() : Eigen::Vector3f::UnitY();
  return n;
}

}  // namespace holocap
