// The gateway's Prometheus metrics (prometheus-cpp core; libraries.md §10), served as text on
// GET /metrics by StreamServer. All members are thread-safe (prometheus-cpp atomics).
#pragma once

#include <prometheus/counter.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace holocap::server {

class GatewayMetrics {
 public:
  GatewayMetrics();

  // Prometheus text exposition format 0.0.4: these metrics, then the added collectables'.
  std::string Serialize() const;

  // Metrics served after these (the gateway adds the capture counters, CaptureMetrics). Held
  // weakly: one that is gone is skipped. Thread-safe.
  void AddCollectable(std::weak_ptr<prometheus::Collectable> collectable);

  prometheus::Counter* frames_in = nullptr;              // holocap_stream_frames_in_total
  prometheus::Counter* frames_out = nullptr;             // holocap_stream_frames_out_total (per client send)
  prometheus::Counter* client_latest_drops = nullptr;    // holocap_stream_frame_drops_total{queue="client_latest"}
  prometheus::Counter* bytes_sent = nullptr;             // holocap_stream_bytes_sent_total
  prometheus::Counter* rejected_token = nullptr;         // holocap_stream_rejected_total{reason="token"}
  prometheus::Counter* rejected_origin = nullptr;        // …{reason="origin"}
  prometheus::Counter* rejected_full = nullptr;          // …{reason="connections"}
  prometheus::Counter* rejected_protocol = nullptr;      // …{reason="protocol"} (bad hello, too big, malformed)
  prometheus::Counter* rejected_slow = nullptr;          // …{reason="slow"} (stopped reading)
  prometheus::Gauge* clients = nullptr;                  // holocap_stream_clients (streaming)
  prometheus::Histogram* encode_seconds = nullptr;       // holocap_stream_encode_seconds
  prometheus::Histogram* send_seconds = nullptr;         // holocap_stream_send_seconds: Publish → write done

 private:
  std::shared_ptr<prometheus::Registry> registry_;
  mutable std::mutex extra_mutex_;
  std::vector<std::weak_ptr<prometheus::Collectable>> extra_;  // guarded by extra_mutex_
};

}  // namespace holocap::server
