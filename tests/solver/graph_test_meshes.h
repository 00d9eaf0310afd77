// Analytic, welded test meshes for the ED-graph, skinning and warp tests: a UV sphere and an open
// tube, both with consistent counter-clockwise-from-outside triangles and exact normals.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <numbers>

#include "core/mesh.h"

namespace holocap::testing {

// Sphere of `radius_m` at `centre`: `rings` latitude rings between two pole vertices, `segments`
// vertices per ring. Area 4πr².
inline TriangleMesh MakeUvSphere(float radius_m, int rings, int segments,
                                 const Eigen::Vector3f& centre = Eigen::Vector3f::Zero()) {
  TriangleMesh m;
  const double pi = std::numbers::pi;
  m.vertices.push_back(centre + Eigen::Vector3f(0, radius_m, 0));
  m.normals.push_back(Eigen::Vector3f(0, 1, 0));
  for (int r = 1; r <= rings; ++r) {
    const double phi = pi * r / (rings + 1);
    for (int s = 0; s < segments; ++s) {
      const double theta = 2 * pi * s / segments;
      const Eigen::Vector3f n(static_cast<float>(std::sin(phi) * std::cos(theta)), static_cast<float>(std::cos(phi)),
                              static_cast<float>(std::sin(phi) * std::sin(theta)));
      m.vertices.push_back(centre + radius_m * n);
      m.normals.push_back(n);
    }
  }
  const int south = static_cast<int>(m.vertices.size());
  m.vertices.push_back(centre + Eigen::Vector3f(0, -radius_m, 0));
  m.normals.push_back(Eigen::Vector3f(0, -1, 0));
  auto ring = [&](int r, int s) { return 1 + (r - 1) * segments + (s % segments); };
  for (int s = 0; s < segments; ++s) m.triangles.emplace_back(0, ring(1, s + 1), ring(1, s));
  for (int r = 1; r < rings; ++r)
    for (int s = 0; s < segments; ++s) {
      m.triangles.emplace_back(ring(r, s), ring(r, s + 1), ring(r + 1, s + 1));
      m.triangles.emplace_back(ring(r, s), ring(r + 1, s + 1), ring(r + 1, s));
    }
  for (int s = 0; s < segments; ++s) m.triangles.emplace_back(south, ring(rings, s), ring(rings, s + 1));
  return m;
}

// Open tube (no caps) of `radius_m` around the vertical axis through `centre` (x, z), from y0 to
// y1: `rows` vertex rings, `segments` vertices per ring. Area 2πr·(y1 − y0).
inline TriangleMesh MakeTube(float radius_m, float y0, float y1, int rows, int segments,
                             const Eigen::Vector3f& centre = Eigen::Vector3f::Zero()) {
  TriangleMesh m;
  const double pi = std::numbers::pi;
  for (int r = 0; r < rows; ++r) {
    const float y = y0 + (y1 - y0) * r / (rows - 1);
    for (int s = 0; s < segments; ++s) {
      const double theta = 2 * pi * s / segments;
      const Eigen::Vector3f n(static_cast<float>(std::cos(theta)), 0, static_cast<float>(std::sin(theta)));
      m.vertices.push_back(Eigen::Vector3f(centre.x(), y, centre.z()) + radius_m * n);
      m.normals.push_back(n);
    }
  }
  auto at = [&](int r, int s) { return r * segments + (s % segments); };
  for (int r = 0; r + 1 < rows; ++r)
    for (int s = 0; s < segments; ++s) {
      m.triangles.emplace_back(at(r, s), at(r + 1, s), at(r + 1, s + 1));
      m.triangles.emplace_back(at(r, s), at(r + 1, s + 1), at(r, s + 1));
    }
  return m;
}

// Concatenates two meshes (b's indices shifted), e.g. two separate surfaces.
inline TriangleMesh Concatenate(const TriangleMesh& a, const TriangleMesh& b) {
  TriangleMesh m = a;
  const int offset = static_cast<int>(a.vertices.size());
  m.vertices.insert(m.vertices.end(), b.vertices.begin(), b.vertices.end());
  m.normals.insert(m.normals.end(), b.normals.begin(), b.normals.end());
  for (const Eigen::Vector3i& t : b.triangles) m.triangles.push_back(t + Eigen::Vector3i::Constant(offset));
  return m;
}

}  // namespace holocap::testing
