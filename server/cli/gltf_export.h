// Binary glTF 2.0 (.glb) export of a TriangleMesh through tinygltf (Debian's libtinygltf): one
// mesh, one node, POSITION (with min/max), NORMAL when present, COLOR_0 (normalised RGB bytes)
// when present, uint32 indices. `holocap reconstruct --format glb` writes it; the file replaces
// `path` atomically. Errors: kInvalidArgument for an empty mesh, kDataLoss for a failed write.
#pragma once

#include <string>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap::server {

Status WriteGlb(const TriangleMesh& mesh, const std::string& path);

}  // namespace holocap::server
