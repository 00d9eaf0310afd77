// Midpoint subdivision and area-weighted vertex normals of a TriangleMesh (used by `holocap
// align --subdivide` and the tests that need a denser copy of a surface).
//
// Example usage:
//   TriangleMesh dense = SubdivideMidpoints(SubdivideMidpoints(mesh));   // 16 triangles per triangle
//   dense.normals = AreaWeightedNormals(dense);
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/mesh.h"

namespace holocap {

// One 1-to-4 midpoint subdivision: every edge gets its midpoint (colour of its first end), every
// triangle four. The surface is unchanged (the new vertices lie on the old triangles) and the new
// vertices are numbered by first use in triangle order, so two meshes with the same triangles
// (a simulated take's GT frames) keep one vertex order. Normals are not carried (recompute them).
// Written by hand: OpenMesh's uniform subdividers (Loop, √3, …) move the vertices.
TriangleMesh SubdivideMidpoints(const TriangleMesh& mesh);

// Area-weighted vertex normals (a vertex without a non-degenerate triangle gets +y).
std::vector<Eigen::Vector3f> AreaWeightedNormals(const TriangleMesh& mesh);

}  // namespace holocap
