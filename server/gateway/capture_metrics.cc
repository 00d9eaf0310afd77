#include "server/gateway/capture_metrics.h"

#include <prometheus/text_serializer.h>

#include <array>

namespace holocap::server {
namespace {

using prometheus::BuildCounter;
using prometheus::BuildGauge;

// Raises a counter to `value` (the message carries totals; prometheus-cpp counters only add).
void RaiseTo(prometheus::Counter* c, double value) {
  const double delta = value - c->Value();
  if (delta > 0) c->Increment(delta);
}

constexpr std::array<capture::BarState, 4> kStates = {capture::BarState::kWaiting, capture::BarState::kOk,
                                                      capture::BarState::kOutOfSync, capture::BarState::kSilent};

}  // namespace

struct CaptureMetrics::Bar {
  prometheus::Counter *frames, *missing, *excluded, *incomplete, *disconnects, *reconnects;
  prometheus::Gauge *fps, *offset, *up, *connected;
  std::array<prometheus::Gauge*, 4> state;
  std::map<std::string, prometheus::Counter*> events;
};

CaptureMetrics::CaptureMetrics() : registry_(std::make_shared<prometheus::Registry>()) {
  frames_ = &BuildCounter().Name("holocap_capture_frames_total").Help("Frames pushed to the synchroniser, per bar")
                 .Register(*registry_);
  missing_ = &BuildCounter().Name("holocap_capture_missing_total")
                  .Help("Frame sets without this bar while it was admitted").Register(*registry_);
  excluded_ = &BuildCounter().Name("holocap_capture_excluded_total")
                   .Help("Frame sets without this bar while it was out of sync or silent").Register(*registry_);
  incomplete_ = &BuildCounter().Name("holocap_capture_source_incomplete_total")
                     .Help("Frames the device delivered broken (missing packets, short transfer)").Register(*registry_);
  disconnects_ = &BuildCounter().Name("holocap_capture_source_disconnects_total").Help("Times the device was lost")
                      .Register(*registry_);
  reconnects_ = &BuildCounter().Name("holocap_capture_source_reconnects_total").Help("Times the device came back")
                     .Register(*registry_);
  events_ = &BuildCounter().Name("holocap_capture_source_events_total")
                 .Help("The source's own named counters (e.g. Aravis stream counters), per bar").Register(*registry_);
  fps_ = &BuildGauge().Name("holocap_capture_fps").Help("Frames per second over the last stats interval, per bar")
              .Register(*registry_);
  offset_ = &BuildGauge().Name("holocap_capture_sync_offset_seconds")
                 .Help("The bar's latest offset from its frame set's rig time").Register(*registry_);
  up_ = &BuildGauge().Name("holocap_capture_bar_up").Help("1 while the bar is in sync (state ok), else 0")
             .Register(*registry_);
  state_ = &BuildGauge().Name("holocap_capture_bar_state").Help("1 for the bar's current synchroniser state")
                .Register(*registry_);
  connected_ = &BuildGauge().Name("holocap_capture_source_connected").Help("1 while the device is connected")
                    .Register(*registry_);
  sets_ = &BuildCounter().Name("holocap_capture_sets_total").Help("Frame sets the synchroniser emitted")
               .Register(*registry_).Add({});
  published_ = &BuildCounter().Name("holocap_capture_published_total").Help("Frame sets written into the frame ring")
                    .Register(*registry_).Add({});
  age_ = &BuildGauge().Name("holocap_capture_stats_age_seconds")
              .Help("Age of the capture stats message when the gateway last read one").Register(*registry_).Add({});
  generation_ = &BuildGauge().Name("holocap_capture_worker_generation")
                     .Help("Capture workers attached to the frame ring so far (1 + restarts)").Register(*registry_).Add({});
}

CaptureMetrics::~CaptureMetrics() = default;

CaptureMetrics::Bar& CaptureMetrics::ForBar(const std::string& id) {
  std::unique_ptr<Bar>& b = bars_[id];
  if (b) return *b;
  b = std::make_unique<Bar>();
  const prometheus::Labels l = {{"bar", id}};
  b->frames = &frames_->Add(l);
  b->missing = &missing_->Add(l);
  b->excluded = &excluded_->Add(l);
  b->incomplete = &incomplete_->Add(l);
  b->disconnects = &disconnects_->Add(l);
  b->reconnects = &reconnects_->Add(l);
  b->fps = &fps_->Add(l);
  b->offset = &offset_->Add(l);
  b->up = &up_->Add(l);
  b->connected = &connected_->Add(l);
  for (size_t i = 0; i < kStates.size(); ++i) b->state[i] = &state_->Add({{"bar", id}, {"state", capture::BarStateName(kStates[i])}});
  return *b;
}

void CaptureMetrics::Update(const ipc::CaptureStatsMessage& m, uint64_t now_ns) {
  std::lock_guard<std::mutex> lock(mu_);
  RaiseTo(sets_, static_cast<double>(m.sets));
  RaiseTo(published_, static_cast<double>(m.published));
  age_->Set(now_ns > m.monotonic_ns ? static_cast<double>(now_ns - m.monotonic_ns) / 1e9 : 0.0);
  generation_->Set(static_cast<double>(m.generation));
  for (const capture::BarLiveStats& s : m.bars) {
    Bar& b = ForBar(s.id);
    RaiseTo(b.frames, static_cast<double>(s.frames));
    RaiseTo(b.missing, static_cast<double>(s.missing));
    RaiseTo(b.excluded, static_cast<double>(s.excluded));
    RaiseTo(b.incomplete, static_cast<double>(s.health.incomplete));
    RaiseTo(b.disconnects, static_cast<double>(s.health.disconnects));
    RaiseTo(b.reconnects, static_cast<double>(s.health.reconnects));
    b.fps->Set(s.fps);
    b.offset->Set(static_cast<double>(s.offset_ns) / 1e9);
    b.up->Set(s.state == capture::BarState::kOk ? 1.0 : 0.0);
    b.connected->Set(s.health.connected ? 1.0 : 0.0);
    for (size_t i = 0; i < kStates.size(); ++i) b.state[i]->Set(s.state == kStates[i] ? 1.0 : 0.0);
    for (const auto& [name, value] : s.health.counters) {
      prometheus::Counter*& c = b.events[name];
      if (c == nullptr) c = &events_->Add({{"bar", s.id}, {"counter", name}});
      RaiseTo(c, static_cast<double>(value));
    }
  }
}

std::string CaptureMetrics::Serialize() const {
  return prometheus::TextSerializer().Serialize(registry_->Collect());
}

}  // namespace holocap::server
