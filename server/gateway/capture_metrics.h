// The capture counters as Prometheus metrics in the gateway (prometheus-cpp core, like
// GatewayMetrics): Update() takes the capture worker's latest stats message (server/ipc/
// capture_stats_message.h, read from the capture stats ring) and sets, per bar (label `bar`):
//   holocap_capture_frames_total, _missing_total, _excluded_total          counters
//   holocap_capture_source_incomplete_total, _disconnects_total, _reconnects_total  counters
//   holocap_capture_source_events_total{counter="…"}   the source's named counters (Aravis stream counters …)
//   holocap_capture_fps, holocap_capture_sync_offset_seconds               gauges
//   holocap_capture_bar_up (1 while the bar is in sync), holocap_capture_bar_state{state="…"} (1 for the current)
//   holocap_capture_source_connected                                       gauge
// and, without labels, holocap_capture_sets_total, holocap_capture_published_total,
// holocap_capture_stats_age_seconds (since the message was written; set on Update),
// holocap_capture_worker_generation. The stats totals only grow within one supervisor run (the
// worker carries them over its restarts); a counter is raised to the message's value, never lowered.
//
// Example usage:
//   auto metrics = std::make_shared<CaptureMetrics>();
//   server_options.extra_metrics.push_back(metrics->registry());  // StreamServer: on GET /metrics
//   metrics->Update(message, MonotonicNowNs());
#pragma once

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/registry.h>

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "server/ipc/capture_stats_message.h"

namespace holocap::server {

class CaptureMetrics {
 public:
  CaptureMetrics();
  ~CaptureMetrics();

  void Update(const ipc::CaptureStatsMessage& message, uint64_t now_monotonic_ns);
  std::shared_ptr<prometheus::Registry> registry() const { return registry_; }
  // Prometheus text of these metrics only (tests).
  std::string Serialize() const;

 private:
  struct Bar;
  Bar& ForBar(const std::string& id);

  std::shared_ptr<prometheus::Registry> registry_;
  prometheus::Family<prometheus::Counter>* frames_ = nullptr;
  prometheus::Family<prometheus::Counter>* missing_ = nullptr;
  prometheus::Family<prometheus::Counter>* excluded_ = nullptr;
  prometheus::Family<prometheus::Counter>* incomplete_ = nullptr;
  prometheus::Family<prometheus::Counter>* disconnects_ = nullptr;
  prometheus::Family<prometheus::Counter>* reconnects_ = nullptr;
  prometheus::Family<prometheus::Counter>* events_ = nullptr;
  prometheus::Family<prometheus::Gauge>* fps_ = nullptr;
  prometheus::Family<prometheus::Gauge>* offset_ = nullptr;
  prometheus::Family<prometheus::Gauge>* up_ = nullptr;
  prometheus::Family<prometheus::Gauge>* state_ = nullptr;
  prometheus::Family<prometheus::Gauge>* connected_ = nullptr;
  prometheus::Counter* sets_ = nullptr;
  prometheus::Counter* published_ = nullptr;
  prometheus::Gauge* age_ = nullptr;
  prometheus::Gauge* generation_ = nullptr;
  std::mutex mu_;
  std::map<std::string, std::unique_ptr<Bar>> bars_;
};

}  // namespace holocap::server
