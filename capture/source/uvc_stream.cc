#include "capture/source/uvc_stream.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <thread>
#include <type_traits>

namespace holocap::capture {
namespace {

constexpr size_t kUvcHeaderBytes = 12;
constexpr std::chrono::milliseconds kRetry(50);  // header with PTS and SCR, the longest UVC 1.5 header

bool ParseHex16(const std::string& s, uint16_t* out) {
  if (s.empty() || s.size() > 4) return false;
  char* end = nullptr;
  const unsigned long v = std::strtoul(s.c_str(), &end, 16);
  if (end != s.c_str() + s.size()) return false;
  *out = static_cast<uint16_t>(v);
  return true;
}

}  // namespace

Result<UvcStreamOptions> ParseUvcStreamOptions(const SourceUri& uri, int width, int height, bool color) {
  HOLOCAP_RETURN_IF_ERROR(uri.CheckKnownParams({"endpoint", "transfer", "max_payload", "transfers", "packets", "alt",
                                                "reset_after", "fps", "format", "probe", "format_index", "frame_index",
                                                "interval", "probe_len", "clock_window"}));
  UvcStreamOptions o;
  // target: vid:pid[:serial]
  const std::string& t = uri.target;
  const size_t c1 = t.find(':');
  const size_t c2 = c1 == std::string::npos ? std::string::npos : t.find(':', c1 + 1);
  const std::string vid = t.substr(0, c1);
  const std::string pid =
      c1 == std::string::npos ? "" : t.substr(c1 + 1, c2 == std::string::npos ? std::string::npos : c2 - c1 - 1);
  if (!ParseHex16(vid, &o.vid) || !ParseHex16(pid, &o.pid))
    return InvalidArgumentError(fmt::format(
        "source '{}': expected usb:<vid>:<pid>[:<serial>] with 4-digit hex ids (e.g. usb:2bc5:0401)", uri.text));
  if (c2 != std::string::npos) o.serial = t.substr(c2 + 1);
  HOLOCAP_ASSIGN_OR_RETURN(int64_t ep, uri.IntParam("endpoint", 0x81));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t mp, uri.IntParam("max_payload", 16384));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t ra, uri.IntParam("reset_after", 3));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t nt, uri.IntParam("transfers", 4));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t np, uri.IntParam("packets", 32));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t alt, uri.IntParam("alt", -1));
  HOLOCAP_ASSIGN_OR_RETURN(o.fps, uri.DoubleParam("fps", 30));
  if (ep < 0x81 || ep > 0x8f || mp < 16 || mp > (1 << 24) || ra < 1)
    return InvalidArgumentError(fmt::format(
        "source '{}': endpoint must be an IN endpoint 129..143 (0x81..0x8f), max_payload in [16, 16 MiB], "
        "reset_after >= 1",
        uri.text));
  if (nt < 1 || nt > 64 || np < 1 || np > 1024 || alt < -1 || alt > 255 || !(o.fps > 0 && o.fps <= 1000))
    return InvalidArgumentError(fmt::format(
        "source '{}': transfers must be in [1, 64], packets in [1, 1024], alt in [0, 255] (or left out: chosen "
        "for the bandwidth), fps in (0, 1000]",
        uri.text));
  o.transfer = uri.StringParam("transfer", "auto");
  if (o.transfer != "auto" && o.transfer != "bulk" && o.transfer != "iso")
    return InvalidArgumentError(fmt::format(
        "source '{}': transfer must be auto (from the endpoint descriptor), bulk or iso, not '{}'", uri.text,
        o.transfer));
  HOLOCAP_ASSIGN_OR_RETURN(o.format,
                           ParseUvcFormat(uri.StringParam("format", color ? "yuyv" : "mono16"),
                                          fmt::format("source '{}'", uri.text)));
  if (color != (o.format != UvcFormat::kMono16))
    return InvalidArgumentError(fmt::format("source '{}': {} streams take format={}", uri.text,
                                            color ? "colour" : "depth", color ? "yuyv or mjpeg" : "mono16"));
  if (o.format == UvcFormat::kYuyv && width % 2 != 0)
    return InvalidArgumentError(
        fmt::format("source '{}': YUYV needs an even colour width (the rig says {})", uri.text, width));
  HOLOCAP_ASSIGN_OR_RETURN(o.probe, uri.BoolParam("probe", true));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t fmt_index, uri.IntParam("format_index", 1));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t frame_index, uri.IntParam("frame_index", 1));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t interval, uri.IntParam("interval", 0));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t probe_len, uri.IntParam("probe_len", 0));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t clock_window, uri.IntParam("clock_window", 2048));
  if (fmt_index < 1 || fmt_index > 255)
    return InvalidArgumentError(fmt::format(
        "source '{}': format_index={} is not a UVC bFormatIndex (1..255; `lsusb -v` lists the device's "
        "VS_FORMAT_* descriptors in order, the first is 1)",
        uri.text, fmt_index));
  if (frame_index < 1 || frame_index > 255)
    return InvalidArgumentError(fmt::format(
        "source '{}': frame_index={} is not a UVC bFrameIndex (1..255; the VS_FRAME_* descriptor of the rig's size "
        "under the chosen format, the first is 1)",
        uri.text, frame_index));
  if (interval < 0 || interval > 0xffffffffLL)
    return InvalidArgumentError(fmt::format(
        "source '{}': interval={} must be a dwFrameInterval in 100 ns units (333333 for 30 fps), or left out for "
        "1e7 / fps",
        uri.text, interval));
  if (probe_len != 0 && probe_len != 26 && probe_len != 34 && probe_len != 48)
    return InvalidArgumentError(fmt::format(
        "source '{}': probe_len={} must be 26 (UVC 1.0), 34 (1.1) or 48 (1.5), or left out to try 48, 34, 26",
        uri.text, probe_len));
  if (clock_window < 2 || clock_window > (1 << 20))
    return InvalidArgumentError(
        fmt::format("source '{}': clock_window={} must be in [2, 1048576] SCR samples", uri.text, clock_window));
  o.format_index = static_cast<int>(fmt_index);
  o.frame_index = static_cast<int>(frame_index);
  o.interval = interval > 0 ? static_cast<uint32_t>(interval) : static_cast<uint32_t>(std::llround(1e7 / o.fps));
  o.probe_len = static_cast<size_t>(probe_len);
  o.clock_window = static_cast<size_t>(clock_window);
  o.endpoint = static_cast<uint8_t>(ep);
  o.max_payload = static_cast<size_t>(mp);
  o.reset_after = static_cast<int>(ra);
  o.transfers = static_cast<int>(nt);
  o.packets = static_cast<int>(np);
  o.alt_setting = static_cast<int>(alt);
  o.width = width;
  o.height = height;
  return o;
}

UvcStream::UvcStream(std::string uri_text, UvcStreamOptions options, std::unique_ptr<UsbTransport> transport)
    : uri_(std::move(uri_text)),
      o_(std::move(options)),
      transport_(std::move(transport)),
      assembler_(UvcExactFrameBytes(o_.format, o_.width, o_.height), UvcMaxFrameBytes(o_.format, o_.width, o_.height)),
      clock_(o_.clock_window) {}

bool UvcStream::Matches(const UsbDeviceInfo& d) const {
  return d.vid == o_.vid && d.pid == o_.pid && (o_.serial.empty() || d.serial == o_.serial);
}

Result<UsbStreamConfig> UvcStream::ChooseConfig() {
  HOLOCAP_ASSIGN_OR_RETURN(UsbEndpointInfo info, transport_->DescribeEndpoint(o_.endpoint));
  const bool iso = info.type == UsbTransferType::kIsochronous;
  if ((o_.transfer == "bulk" && iso) || (o_.transfer == "iso" && !iso))
    return InvalidArgumentError(fmt::format(
        "transfer={} but endpoint 0x{:02x} is {} in the device's descriptors (use transfer=auto)", o_.transfer,
        o_.endpoint, iso ? "isochronous" : "bulk"));
  UsbStreamConfig c;
  c.endpoint = o_.endpoint;
  c.type = info.type;
  c.interface_number = info.interface_number;
  c.max_payload = o_.max_payload;
  c.transfers = o_.transfers;
  c.packets = o_.packets;
  // UVC probe/commit before any alternate setting but 0 is selected (UVC 1.5 §4.3.1.1).
  size_t payload_bytes = 0;  // the negotiated dwMaxPayloadTransferSize; 0: none
  if (o_.probe) {
    UvcProbeCommit::Request want;
    want.format_index = static_cast<uint8_t>(o_.format_index);
    want.frame_index = static_cast<uint8_t>(o_.frame_index);
    want.frame_interval = o_.interval;
    want.length = o_.probe_len;
    HOLOCAP_ASSIGN_OR_RETURN(UvcProbeControl got, UvcProbeCommit::Negotiate(want, info.interface_number, transport_.get()));
    const size_t exact = UvcExactFrameBytes(o_.format, o_.width, o_.height);
    if (exact > 0 && got.max_video_frame_size > 0 && got.max_video_frame_size < exact)
      return InvalidArgumentError(fmt::format(
          "the device negotiated frames of at most {} bytes (dwMaxVideoFrameSize) but {}x{} {} needs {}: pick the "
          "frame_index= of a {}x{} frame (`lsusb -v`, VS_FRAME_*) or fix the rig's size",
          got.max_video_frame_size, o_.width, o_.height, UvcFormatName(o_.format), exact, o_.width, o_.height));
    payload_bytes = got.max_payload_transfer_size;
    std::lock_guard lock(mu_);
    negotiated_ = got;
    // Variable-size formats (MJPEG): the device's bound replaces the worst-case guess.
    if (exact == 0 && got.max_video_frame_size > 0) assembler_.set_max_bytes(got.max_video_frame_size);
    stats_.counters["uvc_frame_interval_100ns"] = got.frame_interval;
    stats_.counters["uvc_max_video_frame_bytes"] = got.max_video_frame_size;
    stats_.counters["uvc_max_payload_bytes"] = got.max_payload_transfer_size;
    stats_.counters["uvc_probe_len"] = static_cast<int64_t>(got.length);
    if (got.clock_frequency > 0) stats_.counters["uvc_clock_hz"] = got.clock_frequency;
  }
  // Bulk: one read holds a whole payload.
  if (!iso) {
    c.max_payload = std::max(c.max_payload, payload_bytes);
    return c;
  }
  if (info.iso_alt_bytes.empty())
    return NotFoundError(fmt::format("endpoint 0x{:02x} is isochronous but no alternate setting of interface {} has it",
                                     o_.endpoint, info.interface_number));
  if (o_.alt_setting >= 0) {
    auto it = std::find_if(info.iso_alt_bytes.begin(), info.iso_alt_bytes.end(),
                           [&](const auto& a) { return a.first == o_.alt_setting; });
    if (it == info.iso_alt_bytes.end())
      return InvalidArgumentError(fmt::format("alt={}: no such alternate setting of interface {} has endpoint 0x{:02x}",
                                              o_.alt_setting, info.interface_number, o_.endpoint));
    c.alt_setting = it->first;
    c.packet_bytes = it->second;
    return c;
  }
  // The negotiated payload size (one payload per packet), or without a negotiation the
  // bandwidth: a frame's bytes (MJPEG: as much as YUYV, its worst case) at fps, spread over the
  // bus's service intervals, plus one payload header per interval.
  const double frame_bytes = static_cast<double>(o_.width) * o_.height * 2;
  const int need = payload_bytes > 0 ? static_cast<int>(std::min<size_t>(payload_bytes, 1 << 30))
                                     : static_cast<int>(std::ceil(frame_bytes * o_.fps /
                                                                  std::max(1, info.intervals_per_second))) +
                                           static_cast<int>(kUvcHeaderBytes);
  std::vector<std::pair<int, int>> alts = info.iso_alt_bytes;
  std::sort(alts.begin(), alts.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
  auto fit = std::find_if(alts.begin(), alts.end(), [&](const auto& a) { return a.second >= need; });
  if (fit == alts.end()) {
    fit = alts.end() - 1;  // the widest there is; frames will be late or dropped
    std::lock_guard lock(mu_);
    stats_.counters["usb_iso_bandwidth_short"] = 1;
  }
  c.alt_setting = fit->first;
  c.packet_bytes = fit->second;
  std::lock_guard lock(mu_);
  stats_.counters["usb_iso_need_bytes"] = need;
  return c;
}

Status UvcStream::Open() {
  for (const UsbDeviceInfo& d : transport_->Enumerate()) {
    if (!Matches(d)) continue;
    Status s = transport_->Open(d);
    if (s.ok()) {
      Result<UsbStreamConfig> c = ChooseConfig();
      s = c.status();
      if (c.ok()) {
        config_ = *c;
        s = transport_->StartStream(config_);
      }
    }
    if (!s.ok()) {
      transport_->Close();
      return s.WithContext(fmt::format("source '{}'", uri_));
    }
    open_ = true;
    device_ = d;
    errors_in_row_ = 0;
    ready_.clear();
    std::lock_guard lock(mu_);
    assembler_.Reset();
    clock_.Reset();
    clock_seen_ = false;
    stats_.connected = true;
    stats_.counters["usb_isochronous"] = config_.type == UsbTransferType::kIsochronous ? 1 : 0;
    stats_.counters["usb_alt_setting"] = config_.alt_setting;
    if (config_.type == UsbTransferType::kIsochronous) stats_.counters["usb_iso_packet_bytes"] = config_.packet_bytes;
    return OkStatus();
  }
  return NotFoundError(fmt::format("source '{}': no USB device {:04x}:{:04x}{} (check the cable and `lsusb`)", uri_,
                                   o_.vid, o_.pid, o_.serial.empty() ? "" : " serial " + o_.serial));
}

void UvcStream::Close() {
  if (open_) transport_->Close();
  open_ = false;
  ready_.clear();
  std::lock_guard lock(mu_);
  stats_.connected = false;
}

void UvcStream::Lose() {
  transport_->Close();
  open_ = false;
  next_retry_ = std::chrono::steady_clock::now() + kRetry;
  ready_.clear();
  std::lock_guard lock(mu_);
  assembler_.Reset();
  stats_.connected = false;
  ++stats_.disconnects;
}

Status UvcStream::Restart() {
  {
    std::lock_guard lock(mu_);
    ++stats_.counters["usb_resets"];
    assembler_.Reset();
  }
  ready_.clear();
  HOLOCAP_RETURN_IF_ERROR(transport_->Reset());
  {
    std::lock_guard lock(mu_);
    clock_.Reset();
    clock_seen_ = false;
  }
  // A reset device forgot the committed format: negotiate again.
  HOLOCAP_ASSIGN_OR_RETURN(config_, ChooseConfig());
  return transport_->StartStream(config_);
}

void UvcStream::Process(const UsbTransfer& t) {
  const int64_t received =
      (t.received == std::chrono::steady_clock::time_point{} ? std::chrono::steady_clock::now() : t.received)
          .time_since_epoch()
          .count();
  static_assert(std::is_same_v<std::chrono::steady_clock::duration, std::chrono::nanoseconds>);
  auto feed = [&](std::span<const uint8_t> p) {
    uint32_t stc = 0;
    uint16_t sof = 0;
    if (UvcPayloadAssembler::ParseScr(p, &stc, &sof)) {
      clock_.AddSample(stc, received);
      clock_seen_ = true;
    }
    assembler_.Feed(p, &done_, received);
  };
  if (t.packets.empty()) {
    feed(t.data);
  } else {
    ++stats_.counters["usb_iso_transfers"];
    for (const UsbIsoPacket& p : t.packets) {
      if (p.status != UsbIsoPacket::Status::kCompleted) {
        ++stats_.counters["usb_iso_packet_errors"];
        assembler_.MarkLost(UvcPayloadAssembler::Cause::kLostPacket);
        continue;
      }
      feed(p.data);
    }
  }
  for (UvcPayloadAssembler::Frame& f : done_) {
    if (clock_seen_) {
      // The PTS through the clock fit; until it has enough samples, the first payload's
      // receive time (host clock either way, so stamps do not jump between clocks).
      std::optional<int64_t> h = f.has_pts ? clock_.ToHost(f.pts) : std::nullopt;
      f.host_ns = h ? *h : f.received_ns;
      if (h) ++stats_.counters["uvc_clock_mapped_frames"];
    }
    ready_.push_back(std::move(f));
  }
  done_.clear();
}

UvcStream::Outcome UvcStream::Next(std::chrono::milliseconds timeout, UvcPayloadAssembler::Frame* out) {
  // Hotplug events carry no serial (reading it needs a control transfer, not allowed in the
  // callback): a removal is matched by bus and address, an arrival by vid:pid.
  for (const UsbHotplugEvent& e : transport_->TakeHotplugEvents()) {
    if (e.device.vid != o_.vid || e.device.pid != o_.pid) continue;
    if (!e.arrived && open_ && e.device.bus == device_.bus && e.device.address == device_.address) Lose();
    if (e.arrived) next_retry_ = {};  // try at once
  }
  if (!open_) {
    // Enumeration opens every device to read serials, so a gone device is looked for every
    // kRetry (a hotplug arrival makes it come sooner).
    const auto now = std::chrono::steady_clock::now();
    if (now >= next_retry_) {
      next_retry_ = now + kRetry;
      if (Open().ok()) {
        std::lock_guard lock(mu_);
        ++stats_.reconnects;
      }
    }
    if (!open_) {
      std::this_thread::sleep_for(timeout);
      return Outcome::kDisconnected;
    }
  }
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  do {
    if (!ready_.empty()) {
      *out = std::move(ready_.front());
      ready_.pop_front();
      std::lock_guard lock(mu_);
      ++stats_.frames;
      return Outcome::kFrame;
    }
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    const UsbTransfer t = transport_->Next(std::max(left, std::chrono::milliseconds(1)));
    switch (t.result) {
      case UsbTransfer::Result::kTimedOut: break;
      case UsbTransfer::Result::kNoDevice: Lose(); return Outcome::kDisconnected;
      case UsbTransfer::Result::kOverrun: {
        std::lock_guard lock(mu_);
        ++stats_.counters["usb_overruns"];
        assembler_.MarkLost(UvcPayloadAssembler::Cause::kOverrun);
        break;
      }
      case UsbTransfer::Result::kError: {
        {
          std::lock_guard lock(mu_);
          ++stats_.counters["usb_transfer_errors"];
          assembler_.MarkLost(UvcPayloadAssembler::Cause::kLostPacket);
        }
        if (++errors_in_row_ >= o_.reset_after) {
          errors_in_row_ = 0;
          if (!Restart().ok()) {
            Lose();
            return Outcome::kDisconnected;
          }
        }
        break;
      }
      case UsbTransfer::Result::kCompleted: {
        errors_in_row_ = 0;
        std::lock_guard lock(mu_);
        Process(t);
        break;
      }
    }
  } while (std::chrono::steady_clock::now() < deadline || !ready_.empty());
  return Outcome::kTimeout;
}

UvcStream::Stats UvcStream::stats() const {
  std::lock_guard lock(mu_);
  Stats s = stats_;
  s.dropped = assembler_.dropped();
  for (const auto& [k, v] : assembler_.counters()) s.counters[k] += v;
  return s;
}

}  // namespace holocap::capture
