// OUT/manifest.json of a reconstruction output folder (docs/formats.md): which mesh file holds
// which frame. `holocap reconstruct` writes it; `holocap eval` reads it.
//
//   {"format": "holocap-meshes", "version": 1, "fps": 30, "units": "m", "up": "+y",
//    "handedness": "right", "frame_count": 120, "frames": [{"frame": 0, "file": "mesh/000000.ply"}, ...]}
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(MeshManifest m, ReadMeshManifest("OUT/manifest.json"));
//   for (const MeshManifestFrame& f : m.frames) ReadPly((dir / f.file).string());
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/status.h"

namespace holocap {

struct MeshManifestFrame {
  int64_t frame = 0;  // frame number in the source sequence (frames.csv's `frame`)
  std::string file;   // path relative to the manifest's folder, '/'-separated
};

struct MeshManifest {
  double fps = 30.0;  // frames per second of the source sequence, > 0
  std::vector<MeshManifestFrame> frames;
};

// Writes `path` atomically (path.tmp, then rename), pretty-printed. Errors: kInvalidArgument for
// fps <= 0, an empty or absolute file, or a repeated frame number; kDataLoss for a failed write.
Status WriteMeshManifest(const MeshManifest& manifest, const std::string& path);

// Reads and validates. Errors: kNotFound for a missing file; kInvalidArgument naming the file and
// the field, e.g. "OUT/manifest.json: frames[3].file: expected a string", for malformed JSON, a
// wrong format/version, a missing or mistyped field, a negative or repeated frame, or an absolute
// or '..' file path (files must stay inside the output folder).
Result<MeshManifest> ReadMeshManifest(const std::string& path);

}  // namespace holocap
