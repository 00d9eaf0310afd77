// Source URIs of rig.yaml's `source:` maps: "<scheme>:<target>[?key=value&key=value]".
//   replay:takes/walk?sensor=bar2&realtime=0
//   sim:configs/sim/walk.yaml?offset_ns=12000000&fault_from_frame=30
//   aravis:Aravis-Fake-BAR0
//   usb:2bc5:0401:AY1234
// The schemes and their keys are listed in docs/formats.md ("rig.yaml source").
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <string_view>

#include "core/status.h"

namespace holocap::capture {

struct SourceUri {
  std::string text;    // as written
  std::string scheme;  // replay, sim, aravis, usb
  std::string target;  // between ':' and '?'
  std::map<std::string, std::string> params;

  // Typed parameter access; kInvalidArgument naming the URI and key on a malformed value.
  Result<int64_t> IntParam(std::string_view key, int64_t fallback) const;
  Result<double> DoubleParam(std::string_view key, double fallback) const;
  Result<bool> BoolParam(std::string_view key, bool fallback) const;
  std::string StringParam(std::string_view key, const std::string& fallback) const;
  // kInvalidArgument naming the first key not in `allowed`.
  Status CheckKnownParams(std::initializer_list<std::string_view> allowed) const;
};

// kInvalidArgument for an empty scheme or target, an unknown scheme, or a malformed query,
// naming the URI and listing the valid forms.
Result<SourceUri> ParseSourceUri(std::string_view text);

// Clock faults injected into replay and sim sources for sync tests: from frame `from_frame` on,
// stamp += offset_ns + drift_ppm·1e-6·(stamp − stamp at from_frame).
struct TimingFaults {
  int64_t offset_ns = 0;
  double drift_ppm = 0;
  int64_t from_frame = 0;
  // Until `until_frame` (exclusive; -1 = forever): the fault ends, for re-admission tests.
  int64_t until_frame = -1;

  bool any() const { return offset_ns != 0 || drift_ppm != 0; }
  // The faulty stamp of frame `frame` whose true stamp is `stamp_ns`; `base_ns` is the true stamp
  // of frame `from_frame`.
  int64_t Apply(int64_t frame, int64_t stamp_ns, int64_t base_ns) const;
  // offset_ns, drift_ppm, fault_from_frame, fault_until_frame.
  static Result<TimingFaults> FromUri(const SourceUri& uri);
};

}  // namespace holocap::capture
