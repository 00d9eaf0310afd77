// One synchronised frame set as it travels through the frame ring (capture worker → reconstruct
// worker): the frame id, the capture and rig times, and per view the depth (uint16 counts, w×h,
// unit_m), the colour (RGB8, w×h) and the optional mask, plus the views the synchroniser marked
// missing or excluded (no pixels). Little-endian; layout in docs/ipc.md ("Frame set message").
//
// Example usage:
//   std::string payload = EncodeFrameSetMessage({.frame_id = 7, .capture_time_ns = t, .set = set});
//   HOLOCAP_ASSIGN_OR_RETURN(FrameSetMessage m, DecodeFrameSetMessage(payload));
//   pipeline->ProcessFrame(m.set, m.set.rig_time_ns * 1e-9, &mesh);
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "calib/rig.h"
#include "capture/frame.h"
#include "core/status.h"

namespace holocap::server::ipc {

inline constexpr uint32_t kFrameSetMessageHeaderBytes = 64;
inline constexpr uint32_t kFrameSetMessageViewBytes = 64;

struct FrameSetMessage {
  uint64_t frame_id = 0;         // increases across capture-worker restarts
  uint64_t capture_time_ns = 0;  // CLOCK_REALTIME ns when the set was published
  capture::FrameSet set;         // index (the synchroniser's), rig_time_ns, the present frames
  std::vector<int> missing;      // admitted bars without a frame in the set
  std::vector<int> excluded;     // bars out of sync or silent when the set left
};

// The encoded size of `message`.
uint64_t FrameSetMessageBytes(const FrameSetMessage& message);
// The largest message a set of `rig` can make: every view with depth, colour and mask at the rig's
// sizes. The frame ring's slot must hold this (capture.frame_slot_bytes 0 sizes it so).
uint64_t MaxFrameSetMessageBytes(const calib::Rig& rig);
// Encodes into *out (reusing its buffer).
void EncodeFrameSetMessage(const FrameSetMessage& message, std::string* out);
std::string EncodeFrameSetMessage(const FrameSetMessage& message);
// kDataLoss naming the field for a short buffer, a bad magic or version, or sizes that do not add up.
Result<FrameSetMessage> DecodeFrameSetMessage(std::string_view bytes);

}  // namespace holocap::server::ipc
