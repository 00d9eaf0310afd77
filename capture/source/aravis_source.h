// aravis:<device-id>[?fps=F&packet_size=N&buffers=N&lost_after_ms=MS&retry_ms=MS]: a GigE Vision
// or USB3 Vision camera through Aravis 0.8. The depth camera streams Mono16 (counts in the rig's
// depth.unit_m) at the rig's depth size; an optional colour camera (source.color) streams RGB8,
// or Mono8 expanded to grey RGB, at the colour size, paired with depth by nearest timestamp
// within half a period.
//
// Stream setup (reliability.md §2.2, libraries.md §2.4): packet resend ALWAYS, socket buffer
// AUTO, `buffers` stream buffers (default 16), continuous acquisition, optional frame rate and
// packet size. Every Aravis stream info (n_completed_buffers, n_failures, n_underruns,
// n_timeouts, n_missing_packets, n_resend_requests, n_resent_packets, ...) is exported in
// SourceHealth::counters under "aravis_<name>", plus "frame_id_gaps" (frames the camera numbered
// but never delivered).
//
// Loss and return: Aravis reports control-lost only after ~5 s, so the source also declares the
// camera lost after `lost_after_ms` without a buffer (default 200 ms). It then drops the camera
// (released on a background thread, as releasing a dead GigE device blocks) and retries every
// `retry_ms` (default 50 ms) by the address it was found at, so a camera that comes back
// streams again within about retry_ms plus the open time.
#pragma once

#include <memory>

#include "calib/rig.h"
#include "capture/source/capture_rig.h"
#include "capture/source/sensor_source.h"

namespace holocap::capture {

// kInvalidArgument for bad keys; kNotFound / kUnavailable naming the device id when the camera
// cannot be opened at Start().
Result<std::unique_ptr<SensorSource>> OpenAravisSource(const SensorSourceSpec& spec, const calib::Sensor& sensor,
                                                       int sensor_index);

// Device ids Aravis sees now ("Aravis-Fake-BAR0 (127.0.0.2)" style: id, then address), for
// `holocap devices` and tests.
std::vector<std::string> ListAravisDevices();

}  // namespace holocap::capture
