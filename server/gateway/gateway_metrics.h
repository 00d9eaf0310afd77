// The gateway's Prometheus metrics (prometheus-cpp core; libraries.md §10), served as text on
// GET /metrics by StreamServer. All members are thread-safe (prometheus-cpp atomics).
#pragma once

#include <prometheus/counter.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <memory>
#include <string>
#include <vector>

namespace holocap::server {

class GatewayMetrics {
 public:
  GatewayMetrics();

  // Prometheus text exposition format 0.0.4: these metrics, then every process collectable.
  std::string Serialize() const;

  // Adds metrics that every GatewayMetrics of this process serves after its own (the gateway
  // process adds the capture counters, CaptureMetrics). Held weakly; thread-safe.
  static void AddProcessCollectable(std::weak_ptr<prometheus::Collectable> collectable);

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
};

}  // namespace holocap::server
