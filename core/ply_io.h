// PLY reading and writing for TriangleMesh (binary little-endian and ASCII in; binary
// little-endian out). float32 x y z, optional nx ny nz and red green blue (uchar), faces as
// vertex_indices lists. Vertex order is preserved exactly: ground-truth meshes rely on vertex i
// being the same material point in every frame.
#pragma once

#include <string>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap {

// kNotFound when the file is missing; kDataLoss for a truncated body; kInvalidArgument naming the
// header line for an unsupported or malformed header.
Result<TriangleMesh> ReadPly(const std::string& path);

// Writes atomically (temporary file, then rename). kDataLoss when the disk is full or the write
// fails; the previous file, if any, is left untouched.
Status WritePly(const TriangleMesh& mesh, const std::string& path);

}  // namespace holocap
