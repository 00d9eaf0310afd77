#include "capture/source/usb_source.h"

#include <fmt/format.h>

#include <cstring>
#include <thread>

namespace holocap::capture {
namespace {

bool ParseHex16(const std::string& s, uint16_t* out) {
  if (s.empty() || s.size() > 4) return false;
  char* end = nullptr;
  const unsigned long v = std::strtoul(s.c_str(), &end, 16);
  if (end != s.c_str() + s.size()) return false;
  *out = static_cast<uint16_t>(v);
  return true;
}

}  // namespace

Result<std::unique_ptr<UsbSource>> UsbSource::Open(const SourceUri& uri, const calib::Sensor& sensor, int sensor_index,
                                                   std::unique_ptr<UsbTransport> transport) {
  HOLOCAP_RETURN_IF_ERROR(uri.CheckKnownParams({"endpoint", "max_payload", "reset_after"}));
  auto src = std::unique_ptr<UsbSource>(new UsbSource());
  src->uri_ = uri;
  // target: vid:pid[:serial]
  const std::string& t = uri.target;
  const size_t c1 = t.find(':');
  const size_t c2 = c1 == std::string::npos ? std::string::npos : t.find(':', c1 + 1);
  const std::string vid = t.substr(0, c1);
  const std::string pid = c1 == std::string::npos ? "" : t.substr(c1 + 1, c2 == std::string::npos ? std::string::npos : c2 - c1 - 1);
  if (!ParseHex16(vid, &src->vid_) || !ParseHex16(pid, &src->pid_))
    return InvalidArgumentError(
        fmt::format("source '{}': expected usb:<vid>:<pid>[:<serial>] with 4-digit hex ids (e.g. usb:2bc5:0401)", uri.text));
  if (c2 != std::string::npos) src->serial_ = t.substr(c2 + 1);
  HOLOCAP_ASSIGN_OR_RETURN(int64_t ep, uri.IntParam("endpoint", 0x81));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t mp, uri.IntParam("max_payload", 16384));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t ra, uri.IntParam("reset_after", 3));
  if (ep < 0x81 || ep > 0x8f || mp < 16 || mp > (1 << 24) || ra < 1)
    return InvalidArgumentError(fmt::format(
        "source '{}': endpoint must be an IN endpoint 129..143 (0x81..0x8f), max_payload in [16, 16 MiB], reset_after >= 1",
        uri.text));
  src->endpoint_ = static_cast<uint8_t>(ep);
  src->max_payload_ = static_cast<size_t>(mp);
  src->reset_after_ = static_cast<int>(ra);
  src->sensor_index_ = sensor_index;
  src->width_ = sensor.depth.width;
  src->height_ = sensor.depth.height;
  src->unit_m_ = sensor.depth_unit_m;
  src->transport_ = std::move(transport);
  return src;
}

bool UsbSource::Matches(const UsbDeviceInfo& d) const {
  return d.vid == vid_ && d.pid == pid_ && (serial_.empty() || d.serial == serial_);
}

Status UsbSource::OpenDevice() {
  for (const UsbDeviceInfo& d : transport_->Enumerate()) {
    if (!Matches(d)) continue;
    Status s = transport_->Open(d);
    if (s.ok()) s = transport_->StartStream(endpoint_, max_payload_);
    if (!s.ok()) {
      transport_->Close();
      return s.WithContext(fmt::format("source '{}'", uri_.text));
    }
    open_ = true;
    frame_.clear();
    fid_ = -1;
    errors_in_row_ = 0;
    std::lock_guard lock(mu_);
    health_.connected = true;
    return OkStatus();
  }
  return NotFoundError(fmt::format("source '{}': no USB device {:04x}:{:04x}{} (check the cable and `lsusb`)", uri_.text,
                                   vid_, pid_, serial_.empty() ? "" : " serial " + serial_));
}

Status UsbSource::Start() { return OpenDevice(); }

void UsbSource::Stop() {
  if (open_) transport_->Close();
  open_ = false;
}

void UsbSource::Lose() {
  transport_->Close();
  open_ = false;
  frame_.clear();
  std::lock_guard lock(mu_);
  health_.connected = false;
  ++health_.disconnects;
}

Result<SourceRead> UsbSource::Read(std::chrono::milliseconds timeout) {
  for (const UsbHotplugEvent& e : transport_->TakeHotplugEvents())
    if (Matches(e.device) && !e.arrived && open_) Lose();
  if (!open_) {
    // Enumeration is cheap, so every Read() while disconnected tries (a hotplug arrival only
    // makes it come sooner).
    if (OpenDevice().ok()) {
      std::lock_guard lock(mu_);
      ++health_.reconnects;
    }
    if (!open_) {
      std::this_thread::sleep_for(timeout);
      return SourceRead{ReadOutcome::kDisconnected, {}};
    }
  }
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  const size_t frame_bytes = static_cast<size_t>(width_) * height_ * 2;
  while (std::chrono::steady_clock::now() < deadline) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    UsbTransfer t = transport_->Next(std::max(left, std::chrono::milliseconds(1)));
    if (t.result == UsbTransfer::Result::kTimedOut) continue;
    if (t.result == UsbTransfer::Result::kNoDevice) {
      Lose();
      return SourceRead{ReadOutcome::kDisconnected, {}};
    }
    if (t.result == UsbTransfer::Result::kError) {
      if (++errors_in_row_ >= reset_after_) {
        errors_in_row_ = 0;
        {
          std::lock_guard lock(mu_);
          ++health_.counters["usb_resets"];
        }
        frame_.clear();
        frame_error_ = false;
        fid_ = -1;
        const Status r = transport_->Reset();
        if (!r.ok()) {
          Lose();
          return SourceRead{ReadOutcome::kDisconnected, {}};
        }
        if (!transport_->StartStream(endpoint_, max_payload_).ok()) {
          Lose();
          return SourceRead{ReadOutcome::kDisconnected, {}};
        }
      }
      std::lock_guard lock(mu_);
      ++health_.counters["usb_transfer_errors"];
      continue;
    }
    errors_in_row_ = 0;
    // UVC payload header.
    const std::vector<uint8_t>& p = t.data;
    if (p.size() < 2 || p[0] < 2 || p[0] > p.size()) {
      std::lock_guard lock(mu_);
      ++health_.counters["usb_bad_headers"];
      // The frame in progress lost a payload; between frames, a missing start shows as a short frame.
      if (!frame_.empty()) frame_error_ = true;
      continue;
    }
    const uint8_t hlen = p[0], flags = p[1];
    const int fid = flags & 0x01;
    const bool eof = (flags & 0x02) != 0, has_pts = (flags & 0x04) != 0, err = (flags & 0x40) != 0;
    SourceRead out;
    auto finish = [&]() {
      // Deliver the assembled frame when it is whole.
      const bool whole = !frame_error_ && frame_.size() == frame_bytes;
      if (whole) {
        out.outcome = ReadOutcome::kFrame;
        out.frame.sensor_index = sensor_index_;
        out.frame.stamp_ns = static_cast<int64_t>(pts_) * 1000;
        out.frame.depth.unit_m = unit_m_;
        out.frame.depth.counts = Image<uint16_t>(width_, height_);
        std::memcpy(out.frame.depth.counts.data(), frame_.data(), frame_bytes);
      }
      std::lock_guard lock(mu_);
      if (whole) ++health_.frames;
      else if (!frame_.empty() || frame_error_) ++health_.incomplete;
      frame_.clear();
      frame_error_ = false;
    };
    if (fid_ >= 0 && fid != fid_ && !frame_.empty()) finish();  // FID toggled without EOF
    fid_ = fid;
    if (has_pts && hlen >= 6) std::memcpy(&pts_, p.data() + 2, 4);
    if (err) frame_error_ = true;
    if (frame_.size() + (p.size() - hlen) > frame_bytes) frame_error_ = true;  // overflow: drop the frame
    else frame_.insert(frame_.end(), p.begin() + hlen, p.end());
    if (eof) finish();
    if (out.outcome == ReadOutcome::kFrame) return out;
  }
  return SourceRead{ReadOutcome::kTimeout, {}};
}

SourceHealth UsbSource::health() const {
  std::lock_guard lock(mu_);
  return health_;
}

#ifdef HOLOCAP_CAPTURE_USB
Result<std::unique_ptr<SensorSource>> OpenUsbSource(const SensorSourceSpec& spec, const calib::Sensor& sensor,
                                                    int sensor_index) {
  if (spec.color)
    return InvalidArgumentError(fmt::format("source '{}': usb: sources stream depth only (remove 'color')", spec.depth.text));
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<UsbTransport> transport, MakeLibusbTransport());
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<UsbSource> s, UsbSource::Open(spec.depth, sensor, sensor_index, std::move(transport)));
  return std::unique_ptr<SensorSource>(std::move(s));
}
#endif

}  // namespace holocap::capture
