// Draco encoding of a TriangleMesh for the live stream: positions (quantised), normals
// (octahedral, quantised) and per-vertex sRGB colour (uint8, normalised) as Draco attributes, so
// three.js' DRACOLoader and draco3d decode it as a plain .drc (libraries.md §2.2, §3).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(DracoMesh drc, EncodeDracoMesh(mesh, {.position_bits = 12}));
//   HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh back, DecodeDracoMesh(drc.bytes));
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap::server {

struct DracoOptions {
  int position_bits = 12;  // 11–14 is usual; the error per axis is <= extent / (2^bits - 1) / 2
  int normal_bits = 8;
  int speed = 5;           // Draco encode/decode speed 0 (smallest) … 10 (fastest); 5 for live
  bool normals = true;     // encode mesh.normals when present
  bool colors = true;      // encode mesh.colors when present

  // kInvalidArgument naming the field: bits outside 1…30, speed outside 0…10.
  Status Validate() const;
};

struct DracoMesh {
  std::string bytes;         // the .drc
  uint32_t points = 0;       // vertices a decoder will produce (Draco may split non-manifold vertices)
  uint32_t faces = 0;        // triangles a decoder will produce
  bool has_normals = false;
  bool has_colors = false;
};

// kInvalidArgument for an empty mesh, an index out of range, a non-finite position or normal, or
// normals/colors whose count differs from the vertex count; kInternal when Draco fails.
Result<DracoMesh> EncodeDracoMesh(const TriangleMesh& mesh, const DracoOptions& options = {});

// Decodes a .drc triangle mesh (points in Draco's order). kInvalidArgument for bytes Draco
// rejects, a point cloud, or a mesh without positions.
Result<TriangleMesh> DecodeDracoMesh(std::string_view bytes);

}  // namespace holocap::server
