#include "capture/sync/capture_session.h"

#include <fmt/format.h>

namespace holocap::capture {

int64_t CaptureSession::NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

Result<std::unique_ptr<CaptureSession>> CaptureSession::Create(const calib::Rig& rig,
                                                               std::vector<std::unique_ptr<SensorSource>> sources,
                                                               const CaptureSessionOptions& options) {
  if (sources.size() != rig.sensors.size() || sources.empty())
    return InvalidArgumentError(fmt::format("capture: {} sources for {} sensors", sources.size(), rig.sensors.size()));
  std::vector<int64_t> offsets;
  for (const calib::Sensor& s : rig.sensors) offsets.push_back(s.time_offset_ns);
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<FrameSynchronizer> sync, FrameSynchronizer::Create(offsets, options.sync));
  auto session = std::unique_ptr<CaptureSession>(new CaptureSession());
  session->rig_ = rig;
  session->sources_ = std::move(sources);
  session->options_ = options;
  session->sync_ = std::move(sync);
  session->excluded_.assign(rig.sensors.size(), 0);
  session->last_frames_.assign(rig.sensors.size(), 0);
  session->fps_.assign(rig.sensors.size(), 0.0);
  return session;
}

CaptureSession::~CaptureSession() {
  Stop();
  for (std::thread& t : readers_)
    if (t.joinable()) t.join();
}

void CaptureSession::Stop() {
  stop_ = true;
  cv_.notify_all();
}

void CaptureSession::ReadLoop(int bar) {
  SensorSource& src = *sources_[bar];
  while (!stop_) {
    Result<SourceRead> r = src.Read(options_.read_timeout);
    if (!r.ok()) {
      std::lock_guard lock(mu_);
      if (reader_error_.ok()) reader_error_ = r.status().WithContext(fmt::format("sensor '{}'", rig_.sensors[bar].id));
      stop_ = true;
      cv_.notify_all();
      return;
    }
    if (r->outcome == ReadOutcome::kEndOfStream) break;
    if (r->outcome != ReadOutcome::kFrame) continue;
    r->frame.sensor_index = bar;
    sync_->Push(std::move(r->frame), NowNs());
    {
      std::lock_guard lock(mu_);
      pushed_ = true;
    }
    cv_.notify_all();
  }
  ++ended_;
  cv_.notify_all();
}

std::vector<BarLiveStats> CaptureSession::Stats() const {
  std::vector<BarLiveStats> out;
  std::lock_guard lock(mu_);
  for (int b = 0; b < static_cast<int>(sources_.size()); ++b) {
    const BarSyncStatus st = sync_->status(b);
    BarLiveStats s;
    s.id = rig_.sensors[b].id;
    s.fps = fps_[b];
    s.frames = st.frames;
    s.missing = st.missing;
    s.excluded = excluded_[b];
    s.offset_ns = st.last_offset_ns;
    s.state = st.state;
    s.health = sources_[b]->health();
    out.push_back(std::move(s));
  }
  return out;
}

Status CaptureSession::Run(const CaptureCallbacks& cb) {
  // Each source's reader starts as soon as the source does, so a camera opened early does not
  // queue up stale frames while the others open.
  const int bars = static_cast<int>(sources_.size());
  for (int b = 0; b < bars; ++b) {
    Status started = sources_[b]->Start();
    if (!started.ok()) {
      Stop();
      for (std::thread& t : readers_)
        if (t.joinable()) t.join();
      readers_.clear();
      return started;
    }
    readers_.emplace_back([this, b] { ReadLoop(b); });
  }
  const int64_t start = NowNs();
  int64_t last_stats = start;
  int64_t sets = 0;
  const auto tick = std::chrono::nanoseconds(std::max<int64_t>(1'000'000, options_.sync.period_ns() / 8));
  auto deliver = [&](std::vector<SyncedSet> ready) {
    for (SyncedSet& s : ready) {
      if (options_.max_sets >= 0 && sets >= options_.max_sets) {
        stop_ = true;
        break;
      }
      {
        std::lock_guard lock(mu_);
        for (int b : s.excluded) ++excluded_[b];
      }
      ++sets;
      if (cb.on_set) cb.on_set(std::move(s));
    }
    for (const SyncEvent& e : sync_->TakeEvents())
      if (cb.on_event) cb.on_event(e);
  };
  while (!stop_) {
    {
      std::unique_lock lock(mu_);
      cv_.wait_for(lock, tick, [&] { return pushed_ || stop_.load(); });
      pushed_ = false;
    }
    const int64_t now = NowNs();
    deliver(sync_->Poll(now));
    if (options_.max_sets >= 0 && sets >= options_.max_sets) break;
    if (options_.max_seconds >= 0 && (now - start) * 1e-9 >= options_.max_seconds) break;
    if (ended_ == bars) {
      deliver(sync_->Flush());
      break;
    }
    if ((now - last_stats) * 1e-9 >= options_.stats_interval_s) {
      {
        std::lock_guard lock(mu_);
        const double dt = (now - last_stats) * 1e-9;
        for (int b = 0; b < bars; ++b) {
          const int64_t frames = sync_->status(b).frames;
          fps_[b] = (frames - last_frames_[b]) / dt;
          last_frames_[b] = frames;
        }
      }
      last_stats = now;
      if (cb.on_stats) cb.on_stats(Stats(), sets);
    }
  }
  Stop();
  for (std::thread& t : readers_)
    if (t.joinable()) t.join();
  readers_.clear();
  for (auto& s : sources_) s->Stop();
  std::lock_guard lock(mu_);
  return reader_error_;
}

}  // namespace holocap::capture
