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
  // Texture (atlas/atlas_baker.h): empty, or 3 UVs per triangle (corner c of triangle f at
  // [3f + c]; glTF convention: u right, v down, [0, 1] over `texture`) and the sRGB image.
  std::vector<Eigen::Vector2f> corner_uvs;
  ColorImage texture;

  size_t num_vertices() const { return vertices.size(); }
  size_t num_triangles() const { return triangles.size(); }
  bool empty() const { return triangles.empty(); }
  bool textured() const { return !texture.empty() && corner_uvs.size() == 3 * triangles.size(); }
};

}  // namespace holocap
