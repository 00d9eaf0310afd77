// The 40-byte little-endian header that starts every binary mesh message of the WebSocket
// stream (docs/stream-protocol.md):
//
//   offset size field
//        0    4 magic "HCM1"
//        4    4 header_bytes (u32, 40; a reader skips header_bytes, so later versions may grow it)
//        8    8 frame_id (u64, increases by 1 per published mesh)
//       16    8 capture_time_ns (u64, CLOCK_REALTIME ns since the Unix epoch when the mesh was ready)
//       24    4 geometry_bytes (u32, the Draco .drc that follows the header)
//       28    4 texture_bytes (u32, the atlas JPEG after the geometry; 0 = per-vertex colour)
//       32    4 flags (u32, kStreamFlag* bits)
//       36    4 reserved (u32, 0)
//
// Example usage:
//   std::string message = EncodeStreamHeader({.frame_id = 7, .geometry_bytes = drc.size()}) + drc;
//   HOLOCAP_ASSIGN_OR_RETURN(StreamHeader h, DecodeStreamHeader(message));
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "core/status.h"

namespace holocap::server {

inline constexpr uint32_t kStreamHeaderBytes = 40;
inline constexpr char kStreamMagic[4] = {'H', 'C', 'M', '1'};

// flags bits.
inline constexpr uint32_t kStreamFlagKeyframe = 1u << 0;      // a new topology (every mesh today)
inline constexpr uint32_t kStreamFlagVertexColor = 1u << 1;   // Draco COLOR attribute present
inline constexpr uint32_t kStreamFlagNormals = 1u << 2;       // Draco NORMAL attribute present
inline constexpr uint32_t kStreamFlagsKnown = kStreamFlagKeyframe | kStreamFlagVertexColor | kStreamFlagNormals;

struct StreamHeader {
  uint32_t header_bytes = kStreamHeaderBytes;
  uint64_t frame_id = 0;
  uint64_t capture_time_ns = 0;
  uint32_t geometry_bytes = 0;
  uint32_t texture_bytes = 0;
  uint32_t flags = 0;
  uint32_t reserved = 0;

  friend bool operator==(const StreamHeader&, const StreamHeader&) = default;
};

// The 40 header bytes (header_bytes is always written as 40).
std::string EncodeStreamHeader(const StreamHeader& header);

// Parses the header at the start of `message` and checks it against the message: kInvalidArgument
// for a short message, a wrong magic, header_bytes < 40, or header_bytes + geometry_bytes +
// texture_bytes different from message.size().
Result<StreamHeader> DecodeStreamHeader(std::string_view message);

}  // namespace holocap::server
