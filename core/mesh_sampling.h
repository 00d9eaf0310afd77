// Uniform, area-weighted random points on the surface of a TriangleMesh: the sample sets behind
// the surface-distance metrics of `holocap eval` (accuracy and completeness).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(MeshSamples s, SampleMeshSurface(mesh, {.num_samples = 20000, .seed = 1}));
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap {

struct MeshSamplingOptions {
  int num_samples = 20000;  // number of points to draw; must be > 0
  uint64_t seed = 1;        // std::mt19937_64 seed: the same seed gives the same points
};

// `#samples` points and the triangle each lies on. Points are in the mesh's frame and units.
struct MeshSamples {
  std::vector<Eigen::Vector3d> points;
  std::vector<int> triangles;
};

// Draws points uniformly with respect to surface area: a triangle is picked with probability
// proportional to its area, then a point uniformly inside it (square-root barycentric mapping).
// Degenerate (zero-area) triangles are never picked.
// Errors: kInvalidArgument when num_samples <= 0, a triangle index is out of range, or the mesh has
// no triangles or zero total area.
Result<MeshSamples> SampleMeshSurface(const TriangleMesh& mesh, const MeshSamplingOptions& options);

// Area of each triangle in squared mesh units (`#F` values).
std::vector<double> TriangleAreas(const TriangleMesh& mesh);

}  // namespace holocap
