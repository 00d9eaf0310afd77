// The capture worker's live counters as they travel through the capture stats ring (capture worker
// → gateway, which serves them on GET /metrics): per bar the CaptureSession's BarLiveStats (fps,
// frames, missing, excluded, sync offset, state, source health and its named counters), plus the
// frame sets seen and published. The totals are carried over a capture-worker restart (the new
// worker adds the last published message's totals), so they only grow within one supervisor run.
// Little-endian; layout in docs/ipc.md ("Capture stats message").
//
// Example usage:
//   std::string payload = EncodeCaptureStatsMessage({.sets = n, .bars = session->Stats()});
//   HOLOCAP_ASSIGN_OR_RETURN(CaptureStatsMessage m, DecodeCaptureStatsMessage(payload));
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "capture/sync/capture_session.h"
#include "core/status.h"

namespace holocap::server::ipc {

struct CaptureStatsMessage {
  uint64_t sets = 0;            // frame sets the synchroniser emitted
  uint64_t published = 0;       // frame sets written into the frame ring
  uint64_t generation = 0;      // the frame ring's producer generation of the worker that wrote it
  uint64_t monotonic_ns = 0;    // CLOCK_MONOTONIC when written
  std::vector<capture::BarLiveStats> bars;
};

std::string EncodeCaptureStatsMessage(const CaptureStatsMessage& message);
// kDataLoss naming the field for a short or oversized buffer, a bad magic or version.
Result<CaptureStatsMessage> DecodeCaptureStatsMessage(std::string_view bytes);

// `current` plus the totals of `base` (a previous worker's last message), matched by bar id: the
// counters (sets, published, frames, missing, excluded, health frames, incomplete, disconnects,
// reconnects, named counters) add up; fps, offset, state and connected are `current`'s.
CaptureStatsMessage AddCaptureTotals(const CaptureStatsMessage& base, CaptureStatsMessage current);

}  // namespace holocap::server::ipc
