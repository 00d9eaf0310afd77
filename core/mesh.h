// A triangle mesh in plain arrays: the exchange type between the simulator, ground truth, the
// reconstruction and the writers. Positions in metres in whatever frame the owner states.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/image.h"

namespace holocap {

struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;   // #V positions
  std::vector<Eigen::Vector3i> triangles;  // #F vertex indices, counter-clockwise seen from outside
  std::vector<Eigen::Vector3f> normals;    // empty or #V unit normals
  std::vector<Rgb8> colors;                // empty or #V sRGB colours

  size_t num_vertices() const { return vertices.size(); }
  size_t num_triangles() const { return triangles.size(); }
  bool empty() const { return triangles.empty(); }
};

}  // namespace holocap
