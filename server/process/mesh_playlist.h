// The meshes a replaying producer plays: a `holocap reconstruct` output folder (manifest.json and
// its PLY files, docs/formats.md) or the built-in animated sample, each Draco-encoded once.
// Shared by `holocap serve` (in process) and `holocap reconstruct-worker` (into a mesh ring).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(MeshPlaylist list, LoadMeshPlaylist(meshes_dir, {.position_bits = 12}));
#pragma once

#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/status.h"
#include "server/gateway/draco_mesh_codec.h"

namespace holocap::server {

struct MeshPlaylist {
  std::vector<DracoMesh> meshes;      // in frame order (empty with keep_sources)
  double fps = 30;                    // the manifest's fps (30 for the sample)
  std::vector<double> encode_seconds; // one Draco encode duration per mesh (empty with keep_sources)
  bool sample = false;                // the built-in sample (always loops)
  std::vector<TriangleMesh> sources;  // the meshes as loaded, not encoded; only with keep_sources

  size_t size() const { return meshes.empty() ? sources.size() : meshes.size(); }
};

// `meshes`: a folder with manifest.json, the manifest itself, or "" for the built-in sample.
// Errors carry "--meshes" and the frame number or file, as the CLI reports them. keep_sources
// keeps each mesh as loaded *instead of* encoding it, for a producer that encodes as it publishes
// (like a live one): start-up then costs the reads only.
Result<MeshPlaylist> LoadMeshPlaylist(const std::string& meshes, const DracoOptions& draco, bool keep_sources = false);

// Frame `f` of the `count`-frame built-in sample: a breathing, twisting UV sphere (1 m across,
// centred 1 m above the floor) coloured by its normal.
TriangleMesh SampleMesh(int f, int count);

}  // namespace holocap::server
