// One encoded mesh as it travels through a mesh ring (reconstruct → gateway): the frame id, the
// capture time and the Draco bytes (plus optional atlas JPEG bytes), so the gateway forwards
// them without decoding or re-encoding. Little-endian; layout in docs/ipc.md.
//
// Example usage:
//   std::string payload = EncodeMeshMessage({.frame_id = 7, .capture_time_ns = t, .mesh = drc});
//   HOLOCAP_ASSIGN_OR_RETURN(MeshMessage m, DecodeMeshMessage(payload));
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "core/status.h"
#include "server/gateway/draco_mesh_codec.h"

namespace holocap::server::ipc {

inline constexpr uint32_t kMeshMessageHeaderBytes = 48;

struct MeshMessage {
  uint64_t frame_id = 0;
  uint64_t capture_time_ns = 0;  // CLOCK_REALTIME ns when the mesh was ready
  DracoMesh mesh;                // .drc bytes, points, faces, has_normals, has_colors
  std::string texture;           // atlas JPEG; empty when colour is per vertex
};

// kMeshMessageHeaderBytes + geometry + texture bytes.
std::string EncodeMeshMessage(const MeshMessage& message);
// kDataLoss naming the field for a short buffer, a bad magic or version, or sizes that do not add up.
Result<MeshMessage> DecodeMeshMessage(std::string_view bytes);

}  // namespace holocap::server::ipc
