// A capture rig: calib's rig.yaml plus a `source:` map per sensor naming where its frames come
// from (docs/formats.md, "rig.yaml source"):
//
//   sensors:
//     - id: bar0
//       source: {depth: "aravis:Aravis-Fake-BAR0", color: "aravis:Aravis-Fake-BAR0C"}
//       depth: {...}
//
// The `source:` maps are read here with yaml-cpp and blanked out (commented, so line numbers stay
// right) before the rest goes through calib::ParseRig; calib's Rig is unchanged. Sequences written
// by the recorder get the rig without its sources.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "calib/rig.h"
#include "capture/source/source_uri.h"
#include "core/status.h"

namespace holocap::capture {

struct SensorSourceSpec {
  SourceUri depth;                 // required
  std::optional<SourceUri> color;  // a separate colour stream (aravis, usb); replay and sim carry colour with depth
};

struct CaptureRig {
  calib::Rig rig;
  std::vector<SensorSourceSpec> sources;  // one per rig sensor, same order
};

// Errors name the file, the line and the key (calib's for the rig, ours for `source:`): a sensor
// without `source:`, a `source:` without `depth`, an unknown key, a malformed URI.
Result<CaptureRig> LoadCaptureRig(const std::string& path);
// The same from text; `name` stands for the file in messages. Paths in the URIs are kept as written
// (LoadCaptureRig resolves relative replay:/sim: paths against the rig file's folder).
Result<CaptureRig> ParseCaptureRig(const std::string& text, const std::string& name);

}  // namespace holocap::capture
