// Marching cubes over the allocated bricks of a TsdfVolume, on the device
// (fusion/kernels/marching_cubes.cl; tables: Bourke 1994 / Lorensen & Cline 1987).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh mesh, fusion::ExtractMesh(registry, volume, {}));
//   HOLOCAP_RETURN_IF_ERROR(WritePly(mesh, out_dir / "mesh.ply"));  // binary PLY
//
// The iso-surface tsdf = 0 of every cube whose 8 corners have weight > min_weight, across brick
// borders. Vertices are welded by construction: each lies on one voxel edge (owner voxel, axis),
// created once by its owner, and only edges used by some valid cube get one, so there are no
// duplicates and no unused vertices. Per-vertex colour is interpolated along the edge like the
// position between the endpoints that carry a colour (black when neither does);
// the normal is the interpolated TSDF gradient (central differences, one-sided at
// unobserved neighbours), pointing outwards (towards positive tsdf); triangles wind
// counter-clockwise seen from outside.
//
// Passes: classify (cube cases, used edges marked with atomic_or) → count per brick → host
// exclusive prefix sum over bricks (one read of 2 ints per brick, one write of 4 ints per
// non-empty brick) → emit vertices and triangles (in-brick work-group scans). The output order is
// deterministic: bricks by coordinate (z, then y, then x), voxels x fastest within a brick, so the
// same volume gives the same mesh byte for byte whatever order its bricks were allocated in.
// OpenMesh output is left to the caller (TriangleMesh converts directly); the binary PLY
// goes through core/ply_io.h.
#pragma once

#include "core/cl/program_registry.h"
#include "core/mesh.h"
#include "core/status.h"
#include "fusion/tsdf_volume.h"

namespace holocap::fusion {

struct ExtractMeshOptions {
  float min_weight = 0.0f;  // a cube counts when all 8 corner weights exceed this
  bool normals = true;      // fill TriangleMesh::normals
  bool colors = true;       // fill TriangleMesh::colors
};

// Vertices in metres in the volume's (world) frame. An empty volume gives an empty mesh.
// Errors: kInvalidArgument (min_weight negative or not finite), kNotFound (the registry lacks
// fusion::EmbeddedKernels()), kDeviceError (including a device whose work-groups cannot hold 512
// work-items, or a mesh too large for its buffers).
Result<TriangleMesh> ExtractMesh(cl::ProgramRegistry& registry, const TsdfVolume& volume,
                                 const ExtractMeshOptions& options = {});

}  // namespace holocap::fusion
