#include "capture/source/usb_source.h"

#include <fmt/format.h>

#include <cstdlib>
#include <cstring>
#include <thread>

namespace holocap::capture {

Result<std::unique_ptr<UsbSource>> UsbSource::Open(const SourceUri& uri, const calib::Sensor& sensor, int sensor_index,
                                                   std::unique_ptr<UsbTransport> transport) {
  SensorSourceSpec spec;
  spec.depth = uri;
  return Open(spec, sensor, sensor_index, std::move(transport), nullptr);
}

Result<std::unique_ptr<UsbSource>> UsbSource::Open(const SensorSourceSpec& spec, const calib::Sensor& sensor,
                                                   int sensor_index, std::unique_ptr<UsbTransport> depth_transport,
                                                   std::unique_ptr<UsbTransport> color_transport) {
  HOLOCAP_ASSIGN_OR_RETURN(UvcStreamOptions d,
                           ParseUvcStreamOptions(spec.depth, sensor.depth.width, sensor.depth.height, /*color=*/false));
  auto src = std::unique_ptr<UsbSource>(new UsbSource());
  src->uri_ = spec.depth.text;
  src->sensor_index_ = sensor_index;
  src->unit_m_ = sensor.depth_unit_m;
  src->half_period_ns_ = static_cast<int64_t>(0.5e9 / d.fps);
  if (spec.color) {
    if (spec.color->scheme != "usb")
      return InvalidArgumentError(fmt::format("source '{}': the colour of a usb: depth source must be a usb: URI too, not '{}'",
                                              spec.depth.text, spec.color->text));
    if (!color_transport)
      return InvalidArgumentError(fmt::format("source '{}': a colour stream needs its own transport", spec.color->text));
    HOLOCAP_ASSIGN_OR_RETURN(UvcStreamOptions c, ParseUvcStreamOptions(*spec.color, sensor.color.width,
                                                                       sensor.color.height, /*color=*/true));
    src->uri_ += " + " + spec.color->text;
    src->color_ = std::make_unique<UvcStream>(spec.color->text, std::move(c), std::move(color_transport));
  }
  src->depth_ = std::make_unique<UvcStream>(spec.depth.text, std::move(d), std::move(depth_transport));
  return src;
}

Status UsbSource::Start() {
  HOLOCAP_RETURN_IF_ERROR(depth_->Open());
  if (color_) {
    const Status s = color_->Open();
    if (!s.ok()) {
      depth_->Close();
      return s;
    }
  }
  return OkStatus();
}

void UsbSource::Stop() {
  depth_->Close();
  if (color_) color_->Close();
  colors_.clear();
}

int64_t UsbSource::StampNs(const UvcPayloadAssembler::Frame& f) {
  if (f.host_ns != 0) return f.host_ns;  // the SCR clock fit (uvc_clock.h)
  if (f.has_pts) return static_cast<int64_t>(f.pts) * 1000;
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

void UsbSource::PairColor(Frame* f) {
  // Take colour frames until one is not older than the depth frame's window (or half a period
  // has gone by); older ones nobody will take.
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::nanoseconds(half_period_ns_);
  auto have_late_enough = [&] {
    return !colors_.empty() && colors_.back().stamp_ns >= f->stamp_ns - half_period_ns_;
  };
  while (!have_late_enough() && std::chrono::steady_clock::now() < give_up) {
    const size_t before = colors_.size();
    TakeColor(std::max(std::chrono::duration_cast<std::chrono::milliseconds>(give_up - std::chrono::steady_clock::now()),
                       std::chrono::milliseconds(0)));
    if (colors_.size() == before && !color_->stats().connected) break;
  }
  // Drop the ones too old for this depth frame, then pick the nearest within half a period.
  int64_t stale = 0;
  while (!colors_.empty() && colors_.front().stamp_ns < f->stamp_ns - half_period_ns_) {
    colors_.pop_front();
    ++stale;
  }
  auto best = colors_.end();
  for (auto it = colors_.begin(); it != colors_.end(); ++it)
    if (std::llabs(it->stamp_ns - f->stamp_ns) <= half_period_ns_ &&
        (best == colors_.end() || std::llabs(it->stamp_ns - f->stamp_ns) < std::llabs(best->stamp_ns - f->stamp_ns)))
      best = it;
  bool decoded = false, failed = false;
  if (best != colors_.end()) {
    const UvcStreamOptions& o = color_->options();
    failed = !DecodeUvcColor(o.format, best->bytes, o.width, o.height, &f->color).ok();
    decoded = !failed;
    if (failed) f->color = ColorImage();
    // The frames before it lost to it.
    stale += best - colors_.begin();
    colors_.erase(colors_.begin(), best + 1);
  }
  std::lock_guard lock(mu_);
  health_.counters["color_unpaired"] += stale;
  if (decoded) ++health_.counters["color_paired"];
  if (failed) ++health_.counters["color_decode_errors"];
}

void UsbSource::TakeColor(std::chrono::milliseconds timeout) {
  UvcPayloadAssembler::Frame c;
  if (color_->Next(timeout, &c) != UvcStream::Outcome::kFrame) return;
  colors_.push_back({StampNs(c), std::move(c.bytes)});
  if (colors_.size() > 8) {
    colors_.pop_front();
    std::lock_guard lock(mu_);
    ++health_.counters["color_unpaired"];
  }
}

Result<SourceRead> UsbSource::Read(std::chrono::milliseconds timeout) {
  UvcPayloadAssembler::Frame df;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (true) {
    // With colour, the depth wait is cut into slices and the colour stream is serviced between
    // them: an isochronous stream whose transfers are not reaped and resubmitted loses data.
    if (color_) TakeColor(std::chrono::milliseconds(0));
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    const auto slice = color_ ? std::min(left, std::chrono::milliseconds(2)) : left;
    const UvcStream::Outcome o = depth_->Next(std::max(slice, std::chrono::milliseconds(0)), &df);
    if (o == UvcStream::Outcome::kFrame) break;
    if (o == UvcStream::Outcome::kDisconnected) {
      if (color_) std::this_thread::sleep_until(deadline);  // the slice was short: no busy loop
      return SourceRead{ReadOutcome::kDisconnected, {}};
    }
    if (std::chrono::steady_clock::now() >= deadline) return SourceRead{ReadOutcome::kTimeout, {}};
  }
  SourceRead out;
  out.outcome = ReadOutcome::kFrame;
  Frame& f = out.frame;
  const UvcStreamOptions& o = depth_->options();
  f.sensor_index = sensor_index_;
  f.stamp_ns = StampNs(df);
  f.depth.unit_m = unit_m_;
  f.depth.counts = Image<uint16_t>(o.width, o.height);
  std::memcpy(f.depth.counts.data(), df.bytes.data(), df.bytes.size());
  if (color_) PairColor(&f);
  std::lock_guard lock(mu_);
  ++health_.frames;
  return out;
}

SourceHealth UsbSource::health() const {
  const UvcStream::Stats d = depth_->stats();
  SourceHealth h;
  {
    std::lock_guard lock(mu_);
    h = health_;
  }
  h.incomplete = d.dropped;
  h.disconnects = d.disconnects;
  h.reconnects = d.reconnects;
  h.connected = d.connected;
  for (const auto& [k, v] : d.counters) h.counters[k] += v;
  if (color_) {
    const UvcStream::Stats c = color_->stats();
    h.counters["color_frames"] = c.frames;
    h.counters["color_dropped"] = c.dropped;
    h.counters["color_disconnects"] = c.disconnects;
    h.counters["color_reconnects"] = c.reconnects;
    h.counters["color_connected"] = c.connected ? 1 : 0;
    for (const auto& [k, v] : c.counters) h.counters["color_" + k] += v;
  }
  return h;
}

#ifdef HOLOCAP_CAPTURE_USB
Result<std::unique_ptr<SensorSource>> OpenUsbSource(const SensorSourceSpec& spec, const calib::Sensor& sensor,
                                                    int sensor_index) {
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<UsbTransport> depth, MakeLibusbTransport());
  std::unique_ptr<UsbTransport> color;
  if (spec.color) {
    HOLOCAP_ASSIGN_OR_RETURN(color, MakeLibusbTransport());
  }
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<UsbSource> s,
                           UsbSource::Open(spec, sensor, sensor_index, std::move(depth), std::move(color)));
  return std::unique_ptr<SensorSource>(std::move(s));
}
#endif

}  // namespace holocap::capture
