// Small procedural meshes for the surface-metric and eval tests: an icosphere, vertex normals and
// an offset along them.
#pragma once

#include <Eigen/Geometry>
#include <map>
#include <utility>

#include "core/mesh.h"

namespace holocap::testing {

// A closed, smooth sphere of `radius` around `center`: an icosahedron subdivided `levels` times
// (20·4^levels triangles, counter-clockwise seen from outside), vertices projected onto the sphere.
inline TriangleMesh MakeIcosphere(double radius, int levels, const Eigen::Vector3d& center = Eigen::Vector3d::Zero()) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Eigen::Vector3d> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  for (Eigen::Vector3d& p : v) p.normalize();
  std::vector<Eigen::Vector3i> f = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                                    {11, 10, 2}, {10, 7, 6}, {7, 1, 8}, {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8},
                                    {3, 8, 9}, {4, 9, 5}, {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      return mid[key] = static_cast<int>(v.size()) - 1;
    };
    std::vector<Eigen::Vector3i> next;
    for (const Eigen::Vector3i& tri : f) {
      const int ab = midpoint(tri[0], tri[1]), bc = midpoint(tri[1], tri[2]), ca = midpoint(tri[2], tri[0]);
      next.emplace_back(tri[0], ab, ca);
      next.emplace_back(tri[1], bc, ab);
      next.emplace_back(tri[2], ca, bc);
      next.emplace_back(ab, bc, ca);
    }
    f = std::move(next);
  }
  TriangleMesh mesh;
  for (const Eigen::Vector3d& p : v) mesh.vertices.push_back((center + radius * p).cast<float>());
  mesh.triangles = f;
  return mesh;
}

// Area-weighted vertex normals (unit length).
inline std::vector<Eigen::Vector3f> VertexNormals(const TriangleMesh& mesh) {
  std::vector<Eigen::Vector3d> n(mesh.vertices.size(), Eigen::Vector3d::Zero());
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(), b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    const Eigen::Vector3d fn = (b - a).cross(c - a);
    for (int k = 0; k < 3; ++k) n[t[k]] += fn;
  }
  std::vector<Eigen::Vector3f> out;
  for (const Eigen::Vector3d& x : n) out.push_back(x.normalized().cast<float>());
  return out;
}

// A copy whose vertices moved `offset_m` along their vertex normals (same topology and order).
inline TriangleMesh OffsetAlongNormals(const TriangleMesh& mesh, double offset_m) {
  TriangleMesh out = mesh;
  const std::vector<Eigen::Vector3f> n = VertexNormals(mesh);
  for (size_t i = 0; i < out.vertices.size(); ++i)
    out.vertices[i] = (mesh.vertices[i].cast<double>() + offset_m * n[i].cast<double>()).cast<float>();
  return out;
}

// Two meshes as one soup: b's vertices after a's, its indices shifted (no vertex shared).
inline TriangleMesh MeshUnion(const TriangleMesh& a, const TriangleMesh& b) {
  TriangleMesh m = a;
  const int offset = static_cast<int>(a.vertices.size());
  m.vertices.insert(m.vertices.end(), b.vertices.begin(), b.vertices.end());
  for (const Eigen::Vector3i& t : b.triangles) m.triangles.push_back(t + Eigen::Vector3i::Constant(offset));
  return m;
}

}  // namespace holocap::testing
