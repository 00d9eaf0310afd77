// SimplifyMesh: quadric edge-collapse decimation to a triangle budget with OpenMesh 9's Decimater
// (ModQuadricT for the error, ModNormalFlippingT against folded triangles), before texturing, for
// streaming and light exports (e.g. 50k triangles). Vertex colours ride along (half-edge collapses
// keep surviving vertices where they are); normals are recomputed (area-weighted).
//
// Faces OpenMesh cannot add (a non-manifold edge or vertex in the input) are dropped and counted.
//
// Example usage:
//   atlas::SimplifyReport report;
//   HOLOCAP_RETURN_IF_ERROR(atlas::SimplifyMesh(50000, &mesh, &report));
#pragma once

#include <cstdint>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap::atlas {

struct SimplifyReport {
  int64_t input_triangles = 0;
  int64_t output_triangles = 0;
  int64_t dropped_non_manifold = 0;  // input faces OpenMesh refused
};

// Leaves a mesh already within the budget untouched. kInvalidArgument for max_triangles < 4.
// Drops texture fields (UVs of the old triangles no longer apply).
Status SimplifyMesh(int64_t max_triangles, TriangleMesh* mesh, SimplifyReport* report = nullptr);

// Removes the triangles with two corners at the same position (the same vertex, or two vertices
// with bitwise equal coordinates: marching cubes makes them where the surface passes exactly
// through a voxel corner, and decimation can keep them or form new ones from such vertices). Draco merges such corners and drops the
// face, so a GLB or .drc would decode to fewer triangles than written. Keeps the order of the
// others (and their corner_uvs when there are 3 per triangle); vertices are left as they are.
// Returns how many were removed.
int64_t DropCollapsedTriangles(TriangleMesh* mesh);

}  // namespace holocap::atlas
