// Draco encoding of a TriangleMesh for the live stream: positions (quantised), normals
// (octahedral, quantised) and per-vertex sRGB colour (uint8, normalised) as Draco attributes, so
// three.js' DRACOLoader and draco3d decode it as a plain .drc (libraries.md §2.2, §3). A textured
// mesh (corner_uvs, 3 per triangle) gets a TEX_COORD attribute instead of the colour: one Draco
// point per distinct (vertex, uv) pair, so a UV seam splits the vertex; the atlas image itself
// travels beside the .drc (server/gateway/atlas_jpeg.h).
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
  bool colors = true;      // encode mesh.colors when present (not for a textured mesh: the atlas replaces them)
  bool uvs = true;         // encode mesh.corner_uvs as TEX_COORD when present
  // TEX_COORD bits; the error per UV component is <= uv extent / (2^bits - 1) / 2. 0: from the
  // texture, ⌈log2(max(W, H))⌉ + 4 (under 1/32 texel, well inside the baker's 1/8-texel inset,
  // atlas/atlas_layout.h; as atlas/glb_writer.h), or 12 without one.
  int uv_bits = 0;

  // kInvalidArgument naming the field: bits outside 1…30 (uv_bits: 0 or 1…30), speed outside 0…10.
  Status Validate() const;
};

struct DracoMesh {
  std::string bytes;         // the .drc
  uint32_t points = 0;       // vertices a decoder will produce (Draco may split non-manifold vertices)
  uint32_t faces = 0;        // triangles a decoder will produce
  bool has_normals = false;
  bool has_colors = false;
  bool has_uvs = false;      // a TEX_COORD attribute (2 floats per point, u right, v down)
};

// kInvalidArgument for an empty mesh, an index out of range, a non-finite position, normal or UV,
// normals/colors whose count differs from the vertex count, or corner_uvs that are not 3 per
// triangle; kInternal when Draco fails.
Result<DracoMesh> EncodeDracoMesh(const TriangleMesh& mesh, const DracoOptions& options = {});

// Decodes a .drc triangle mesh (points in Draco's order; a TEX_COORD attribute comes back as
// corner_uvs, 3 per triangle, the texture stays empty). kInvalidArgument for bytes Draco rejects,
// a point cloud, or a mesh without positions.
Result<TriangleMesh> DecodeDracoMesh(std::string_view bytes);

}  // namespace holocap::server
