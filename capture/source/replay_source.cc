#include "capture/source/replay_source.h"

#include <fmt/format.h>

#include <filesystem>
#include <thread>

#include "capture/image_io.h"

namespace holocap::capture {

Result<std::unique_ptr<ReplaySource>> ReplaySource::Open(const SourceUri& uri, const calib::Sensor& sensor,
                                                         int sensor_index) {
  HOLOCAP_RETURN_IF_ERROR(uri.CheckKnownParams(
      {"sensor", "realtime", "rate", "loop", "offset_ns", "drift_ppm", "fault_from_frame", "fault_until_frame"}));
  auto src = std::unique_ptr<ReplaySource>(new ReplaySource());
  src->uri_ = uri;
  src->sensor_index_ = sensor_index;
  HOLOCAP_ASSIGN_OR_RETURN(src->realtime_, uri.BoolParam("realtime", true));
  HOLOCAP_ASSIGN_OR_RETURN(src->rate_, uri.DoubleParam("rate", 1.0));
  HOLOCAP_ASSIGN_OR_RETURN(src->loop_, uri.BoolParam("loop", false));
  HOLOCAP_ASSIGN_OR_RETURN(src->faults_, TimingFaults::FromUri(uri));
  if (!(src->rate_ > 0)) return InvalidArgumentError(fmt::format("source '{}': rate must be > 0", uri.text));
  Result<std::unique_ptr<SequenceReader>> reader = SequenceReader::Open(uri.target);
  if (!reader.ok()) return reader.status().WithContext(fmt::format("source '{}'", uri.text));
  src->reader_ = std::move(*reader);
  const std::string id = uri.StringParam("sensor", sensor.id);
  src->replay_sensor_ = src->reader_->rig().IndexOf(id);
  if (src->replay_sensor_ < 0)
    return InvalidArgumentError(fmt::format("source '{}': the sequence has no sensor '{}' (give ?sensor=ID)", uri.text, id));
  const calib::Sensor& r = src->reader_->rig().sensors[src->replay_sensor_];
  if (r.depth.width != sensor.depth.width || r.depth.height != sensor.depth.height || r.depth_unit_m != sensor.depth_unit_m ||
      r.color.width != sensor.color.width || r.color.height != sensor.color.height)
    return InvalidArgumentError(fmt::format(
        "source '{}': sensor '{}' of the sequence has depth {}x{} ({} m), colour {}x{}; the rig's '{}' has depth {}x{} "
        "({} m), colour {}x{} (use the sequence's rig.yaml for these sensors)",
        uri.text, id, r.depth.width, r.depth.height, r.depth_unit_m, r.color.width, r.color.height, sensor.id,
        sensor.depth.width, sensor.depth.height, sensor.depth_unit_m, sensor.color.width, sensor.color.height));
  src->unit_m_ = r.depth_unit_m;
  return src;
}

Status ReplaySource::Start() {
  start_ = std::chrono::steady_clock::now();
  next_row_ = 0;
  std::lock_guard lock(mu_);
  health_.connected = true;
  return OkStatus();
}

Result<SourceRead> ReplaySource::Read(std::chrono::milliseconds timeout) {
  const std::vector<FrameRow>& rows = reader_->rows();
  // Next row where this sensor has a frame.
  while (true) {
    while (next_row_ < static_cast<int64_t>(rows.size()) && !rows[next_row_].sensor_stamp_ns[replay_sensor_]) ++next_row_;
    if (next_row_ < static_cast<int64_t>(rows.size())) break;
    if (!loop_ || rows.empty()) return SourceRead{ReadOutcome::kEndOfStream, {}};
    const int64_t span = rows.back().time_ns - rows.front().time_ns;
    loop_shift_ns_ += span + static_cast<int64_t>(1e9 / reader_->info().fps);
    next_row_ = 0;
  }
  const FrameRow& row = rows[next_row_];
  const int64_t true_stamp = *row.sensor_stamp_ns[replay_sensor_] + loop_shift_ns_;
  if (emitted_ == 0) first_stamp_ = true_stamp;
  if (emitted_ == faults_.from_frame) fault_base_ns_ = true_stamp;
  if (realtime_) {
    const auto due = start_ + std::chrono::nanoseconds(static_cast<int64_t>((true_stamp - first_stamp_) / rate_));
    const auto now = std::chrono::steady_clock::now();
    if (due - now > timeout) {
      std::this_thread::sleep_for(timeout);
      return SourceRead{ReadOutcome::kTimeout, {}};
    }
    std::this_thread::sleep_until(due);
  }
  SourceRead out;
  out.outcome = ReadOutcome::kFrame;
  Frame& f = out.frame;
  f.sensor_index = sensor_index_;
  f.stamp_ns = faults_.Apply(emitted_, true_stamp, fault_base_ns_);
  HOLOCAP_ASSIGN_OR_RETURN(f.depth, ReadDepthPng(reader_->DepthPath(replay_sensor_, row.frame), unit_m_));
  const std::filesystem::path color = reader_->ColorPath(replay_sensor_, row.frame);
  std::error_code ec;
  if (std::filesystem::exists(color, ec)) {
    HOLOCAP_ASSIGN_OR_RETURN(f.color, ReadColorImage(color));
  }
  const std::filesystem::path mask = reader_->MaskPath(replay_sensor_, row.frame);
  if (std::filesystem::exists(mask, ec)) {
    HOLOCAP_ASSIGN_OR_RETURN(f.mask, ReadMaskPng(mask));
  }
  ++next_row_;
  ++emitted_;
  std::lock_guard lock(mu_);
  ++health_.frames;
  return out;
}

SourceHealth ReplaySource::health() const {
  std::lock_guard lock(mu_);
  return health_;
}

}  // namespace holocap::capture
