// Wavefront OBJ + MTL + PNG for DCC tools (Blender, Maya, MeshLab). OpenMesh's OBJ writer names
// the material file *.mat and writes no map_Kd (libraries.md §2.2), so this one is written by hand.
//
// WriteTexturedObj(mesh, "out/mesh/000012.obj") writes 000012.obj, 000012.mtl (newmtl holocap,
// Kd 1 1 1, map_Kd 000012.png) and 000012.png (the atlas), each replaced atomically, the image and
// material first. `v` per vertex, with the fused vertex colour as the common `v x y z r g b`
// extension when present (MeshLab, Blender; `holocap eval --color` scores it as the per-vertex
// baseline), `vt` per triangle corner (OBJ's v is up: 1 − v of glTF), `vn` per vertex when
// present, `f v/vt[/vn]`. An untextured mesh gets no MTL.
//
// Example usage:
//   HOLOCAP_RETURN_IF_ERROR(atlas::WriteTexturedObj(mesh, "out/mesh/000012.obj"));
#pragma once

#include <string>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap::atlas {

// kInvalidArgument for an empty mesh or a path not ending in .obj; kDataLoss naming the file on a
// failed write.
Status WriteTexturedObj(const TriangleMesh& mesh, const std::string& path, int png_compression = 1);

}  // namespace holocap::atlas
