// Small meshes for the gateway tests: a wavy height-field grid (a manifold with a boundary, so
// Draco keeps every vertex) with per-vertex normals and seeded colours.
#pragma once

#include <cmath>
#include <cstdint>
#include <random>

#include "core/mesh.h"

namespace holocap::server::test_meshes {

// n × n vertices over [-0.5, 0.5]² m at height 1 + 0.1 sin…; colours from a seeded generator.
inline TriangleMesh WavyGrid(int n, uint32_t seed, float phase = 0) {
  TriangleMesh m;
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> byte(0, 255);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const float x = -0.5f + static_cast<float>(i) / (n - 1), z = -0.5f + static_cast<float>(j) / (n - 1);
      const float y = 1.0f + 0.1f * std::sin(6 * x + phase) * std::cos(5 * z);
      m.vertices.emplace_back(x, y, z);
      const float dx = 0.6f * std::cos(6 * x + phase) * std::cos(5 * z);
      const float dz = -0.5f * std::sin(6 * x + phase) * std::sin(5 * z);
      m.normals.push_back(Eigen::Vector3f(-dx, 1, -dz).normalized());
      m.colors.push_back({static_cast<uint8_t>(byte(rng)), static_cast<uint8_t>(byte(rng)),
                          static_cast<uint8_t>(byte(rng))});
    }
  for (int j = 0; j + 1 < n; ++j)
    for (int i = 0; i + 1 < n; ++i) {
      const int a = j * n + i, b = a + 1, c = a + n, d = c + 1;
      m.triangles.emplace_back(a, c, b);
      m.triangles.emplace_back(b, c, d);
    }
  return m;
}

}  // namespace holocap::server::test_meshes
