#include "capture/source/source_uri.h"

#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <set>

namespace holocap::capture {
namespace {

constexpr std::string_view kForms =
    "replay:<sequence dir>, sim:<config.yaml>, aravis:<device-id>, usb:<vid>:<pid>[:<serial>]";

}  // namespace

Result<SourceUri> ParseSourceUri(std::string_view text) {
  SourceUri uri;
  uri.text = std::string(text);
  const size_t colon = text.find(':');
  if (colon == std::string_view::npos || colon == 0)
    return InvalidArgumentError(fmt::format("source '{}': expected <scheme>:<target> ({})", text, kForms));
  uri.scheme = std::string(text.substr(0, colon));
  static const std::set<std::string> kSchemes = {"replay", "sim", "aravis", "usb"};
  if (!kSchemes.count(uri.scheme))
    return InvalidArgumentError(fmt::format("source '{}': unknown scheme '{}' (valid: {})", text, uri.scheme, kForms));
  std::string_view rest = text.substr(colon + 1);
  const size_t q = rest.find('?');
  uri.target = std::string(rest.substr(0, q));
  if (uri.target.empty())
    return InvalidArgumentError(fmt::format("source '{}': empty target after '{}:' ({})", text, uri.scheme, kForms));
  if (q != std::string_view::npos) {
    std::string_view query = rest.substr(q + 1);
    while (!query.empty()) {
      const size_t amp = query.find('&');
      const std::string_view kv = query.substr(0, amp);
      const size_t eq = kv.find('=');
      if (eq == std::string_view::npos || eq == 0)
        return InvalidArgumentError(
            fmt::format("source '{}': query item '{}' is not key=value (e.g. ?realtime=0&offset_ns=5000000)", text, kv));
      const std::string key(kv.substr(0, eq));
      if (uri.params.count(key))
        return InvalidArgumentError(fmt::format("source '{}': query key '{}' given twice", text, key));
      uri.params[key] = std::string(kv.substr(eq + 1));
      if (amp == std::string_view::npos) break;
      query = query.substr(amp + 1);
    }
  }
  return uri;
}

Result<int64_t> SourceUri::IntParam(std::string_view key, int64_t fallback) const {
  auto it = params.find(std::string(key));
  if (it == params.end()) return fallback;
  int64_t v = 0;
  const std::string& s = it->second;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size())
    return InvalidArgumentError(fmt::format("source '{}': key '{}': expected an integer, got '{}'", text, key, s));
  return v;
}

Result<double> SourceUri::DoubleParam(std::string_view key, double fallback) const {
  auto it = params.find(std::string(key));
  if (it == params.end()) return fallback;
  const std::string& s = it->second;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || end != s.c_str() + s.size() || !std::isfinite(v))
    return InvalidArgumentError(fmt::format("source '{}': key '{}': expected a number, got '{}'", text, key, s));
  return v;
}

Result<bool> SourceUri::BoolParam(std::string_view key, bool fallback) const {
  auto it = params.find(std::string(key));
  if (it == params.end()) return fallback;
  const std::string& s = it->second;
  if (s == "1" || s == "true" || s == "on") return true;
  if (s == "0" || s == "false" || s == "off") return false;
  return InvalidArgumentError(fmt::format("source '{}': key '{}': expected 0 or 1, got '{}'", text, key, s));
}

std::string SourceUri::StringParam(std::string_view key, const std::string& fallback) const {
  auto it = params.find(std::string(key));
  return it == params.end() ? fallback : it->second;
}

Status SourceUri::CheckKnownParams(std::initializer_list<std::string_view> allowed) const {
  for (const auto& [key, value] : params) {
    bool known = false;
    for (std::string_view a : allowed) known |= (a == key);
    if (!known)
      return InvalidArgumentError(
          fmt::format("source '{}': unknown key '{}' for {}: (valid: {})", text, key, scheme, fmt::join(allowed, ", ")));
  }
  return OkStatus();
}

int64_t TimingFaults::Apply(int64_t frame, int64_t stamp_ns, int64_t base_ns) const {
  if (!any() || frame < from_frame || (until_frame >= 0 && frame >= until_frame)) return stamp_ns;
  const double drift = drift_ppm * 1e-6 * static_cast<double>(stamp_ns - base_ns);
  return stamp_ns + offset_ns + static_cast<int64_t>(std::llround(drift));
}

Result<TimingFaults> TimingFaults::FromUri(const SourceUri& uri) {
  TimingFaults f;
  HOLOCAP_ASSIGN_OR_RETURN(f.offset_ns, uri.IntParam("offset_ns", 0));
  HOLOCAP_ASSIGN_OR_RETURN(f.drift_ppm, uri.DoubleParam("drift_ppm", 0));
  HOLOCAP_ASSIGN_OR_RETURN(f.from_frame, uri.IntParam("fault_from_frame", 0));
  HOLOCAP_ASSIGN_OR_RETURN(f.until_frame, uri.IntParam("fault_until_frame", -1));
  if (f.from_frame < 0)
    return InvalidArgumentError(fmt::format("source '{}': fault_from_frame must be >= 0", uri.text));
  return f;
}

}  // namespace holocap::capture
