// ReadTexturedObj: reads the OBJ + MTL + PNG that atlas/obj_writer.h writes (and simple triangle
// OBJs from elsewhere) back into a TriangleMesh, for `holocap eval --color` and `holocap export`.
// Written by hand: OpenMesh's reader keeps texcoords per half-edge but drops the `v x y z r g b`
// colour extension and the MTL's map_Kd, both of which we need.
//
// Supported: `v x y z [r g b]` (colours in [0, 1]), `vt u v`, `vn`, triangles `f a b c` with
// `v`, `v/vt`, `v//vn` or `v/vt/vn` corners (1-based or negative), `mtllib`, and in the MTL the
// first `map_Kd` (a PNG or JPEG beside it). Polygons with more than 3 corners are rejected. Normals
// are per vertex (the vn a vertex's corners name). UVs become corner_uvs in glTF convention (1 − v).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh mesh, atlas::ReadTexturedObj("out/mesh/000012.obj"));
#pragma once

#include <string>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap::atlas {

// kNotFound (file, material or texture missing), kInvalidArgument naming file:line and the field
// for malformed content.
Result<TriangleMesh> ReadTexturedObj(const std::string& path);

}  // namespace holocap::atlas
