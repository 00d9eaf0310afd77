#include "capture/source/sim_source.h"

#include <fmt/format.h>

#include <thread>

#include "capture/simulator/subject.h"
#include "core/config.h"

namespace holocap::capture {

Result<std::shared_ptr<SimHub>> SimHub::Create(const std::string& config_path, const calib::Rig& rig,
                                               const std::filesystem::path& source_dir) {
  HOLOCAP_ASSIGN_OR_RETURN(Config config, Config::Load(config_path));
  const ConfigNode root = config.root();
  if (!root.IsMap()) return root.Error("expected a map (subject, fps, seed, frames, ...)");
  HOLOCAP_RETURN_IF_ERROR(root.CheckKnownKeys(
      {"subject", "fps", "seed", "frames", "jitter_ns", "drop_rate", "sensor_noise", "render_floor", "threads"}));
  StudioSimulatorOptions o;
  HOLOCAP_ASSIGN_OR_RETURN(const std::string subject_spec, root.GetOr<std::string>("subject", "cesiumman"));
  HOLOCAP_ASSIGN_OR_RETURN(o.fps, root.GetOr<double>("fps", 30.0));
  HOLOCAP_ASSIGN_OR_RETURN(o.seed, root.GetOr<uint64_t>("seed", 1));
  HOLOCAP_ASSIGN_OR_RETURN(o.jitter_ns, root.GetOr<double>("jitter_ns", 0.0));
  HOLOCAP_ASSIGN_OR_RETURN(o.drop_rate, root.GetOr<double>("drop_rate", 0.0));
  HOLOCAP_ASSIGN_OR_RETURN(o.sensor.enabled, root.GetOr<bool>("sensor_noise", true));
  HOLOCAP_ASSIGN_OR_RETURN(o.render_floor, root.GetOr<bool>("render_floor", true));
  HOLOCAP_ASSIGN_OR_RETURN(o.threads, root.GetOr<int>("threads", 0));
  auto hub = std::make_shared<SimHub>();
  HOLOCAP_ASSIGN_OR_RETURN(hub->frames_, root.GetOr<int64_t>("frames", -1));
  hub->fps_ = o.fps;
  Result<std::unique_ptr<Subject>> subject = MakeSubject(subject_spec, source_dir);
  if (!subject.ok()) return subject.status().WithContext(config_path);
  Result<std::unique_ptr<StudioSimulator>> sim = StudioSimulator::Create(rig, std::move(*subject), o);
  if (!sim.ok()) return sim.status().WithContext(config_path);
  hub->sim_ = std::move(*sim);
  return hub;
}

void SimHub::MarkStarted() {
  std::lock_guard lock(mu_);
  if (!started_) started_ = true, start_ = std::chrono::steady_clock::now();
}

Result<SourceRead> SimHub::Get(int64_t frame, int sensor) {
  std::lock_guard lock(mu_);
  if (frames_ >= 0 && frame >= frames_) return SourceRead{ReadOutcome::kEndOfStream, {}};
  const FrameSet* set = nullptr;
  for (const auto& [f, s] : cache_)
    if (f == frame) set = &s;
  if (set == nullptr) {
    HOLOCAP_ASSIGN_OR_RETURN(SimulatedFrame rendered, sim_->Render(frame));
    cache_.emplace_back(frame, std::move(rendered.frame_set));
    while (cache_.size() > 8) cache_.pop_front();
    set = &cache_.back().second;
  }
  const Frame* f = set->ForSensor(sensor);
  if (f == nullptr) return SourceRead{ReadOutcome::kTimeout, {}};
  return SourceRead{ReadOutcome::kFrame, *f};
}

Result<std::unique_ptr<SimSource>> SimSource::Open(const SourceUri& uri, std::shared_ptr<SimHub> hub, int sensor_index) {
  HOLOCAP_RETURN_IF_ERROR(uri.CheckKnownParams({"realtime", "offset_ns", "drift_ppm", "fault_from_frame", "fault_until_frame"}));
  auto src = std::unique_ptr<SimSource>(new SimSource());
  src->uri_ = uri;
  src->hub_ = std::move(hub);
  src->sensor_index_ = sensor_index;
  HOLOCAP_ASSIGN_OR_RETURN(src->realtime_, uri.BoolParam("realtime", true));
  HOLOCAP_ASSIGN_OR_RETURN(src->faults_, TimingFaults::FromUri(uri));
  return src;
}

Status SimSource::Start() {
  hub_->MarkStarted();
  std::lock_guard lock(mu_);
  health_.connected = true;
  return OkStatus();
}

Result<SourceRead> SimSource::Read(std::chrono::milliseconds timeout) {
  const int64_t frame = next_frame_;
  if (realtime_) {
    const auto due = hub_->start() + std::chrono::nanoseconds(static_cast<int64_t>(1e9 * frame / hub_->fps()));
    if (due - std::chrono::steady_clock::now() > timeout) {
      std::this_thread::sleep_for(timeout);
      return SourceRead{ReadOutcome::kTimeout, {}};
    }
    std::this_thread::sleep_until(due);
  }
  HOLOCAP_ASSIGN_OR_RETURN(SourceRead r, hub_->Get(frame, sensor_index_));
  if (r.outcome == ReadOutcome::kEndOfStream) return r;
  ++next_frame_;
  if (r.outcome != ReadOutcome::kFrame) return r;  // dropped by the simulator: nothing this period
  if (frame == faults_.from_frame) fault_base_ns_ = r.frame.stamp_ns;
  r.frame.stamp_ns = faults_.Apply(frame, r.frame.stamp_ns, fault_base_ns_);
  std::lock_guard lock(mu_);
  ++health_.frames;
  return r;
}

SourceHealth SimSource::health() const {
  std::lock_guard lock(mu_);
  return health_;
}

}  // namespace holocap::capture
