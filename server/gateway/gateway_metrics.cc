#include "server/gateway/gateway_metrics.h"

#include <prometheus/text_serializer.h>

namespace holocap::server {

void GatewayMetrics::AddCollectable(std::weak_ptr<prometheus::Collectable> collectable) {
  std::lock_guard<std::mutex> lock(extra_mutex_);
  extra_.push_back(std::move(collectable));
}

GatewayMetrics::GatewayMetrics() : registry_(std::make_shared<prometheus::Registry>()) {
  using prometheus::BuildCounter;
  frames_in = &BuildCounter().Name("holocap_stream_frames_in_total").Help("Meshes published to the gateway")
                   .Register(*registry_).Add({});
  frames_out = &BuildCounter().Name("holocap_stream_frames_out_total").Help("Mesh messages written to clients")
                    .Register(*registry_).Add({});
  client_latest_drops = &BuildCounter()
                             .Name("holocap_stream_frame_drops_total")
                             .Help("Frames replaced before they were sent, per queue (latest-only policy)")
                             .Register(*registry_)
                             .Add({{"queue", "client_latest"}});
  bytes_sent = &BuildCounter().Name("holocap_stream_bytes_sent_total").Help("Binary mesh bytes written to clients")
                    .Register(*registry_).Add({});
  auto& rejected = BuildCounter()
                       .Name("holocap_stream_rejected_total")
                       .Help("Stream connections closed or refused by the gateway, by reason")
                       .Register(*registry_);
  rejected_token = &rejected.Add({{"reason", "token"}});
  rejected_origin = &rejected.Add({{"reason", "origin"}});
  rejected_full = &rejected.Add({{"reason", "connections"}});
  rejected_protocol = &rejected.Add({{"reason", "protocol"}});
  rejected_slow = &rejected.Add({{"reason", "slow"}});
  clients = &prometheus::BuildGauge().Name("holocap_stream_clients").Help("Clients past the hello, streaming")
                 .Register(*registry_).Add({});
  const prometheus::Histogram::BucketBoundaries buckets = {0.0005, 0.001, 0.002, 0.005, 0.01, 0.02,
                                                           0.033, 0.05, 0.1, 0.25, 0.5, 1.0};
  encode_seconds = &prometheus::BuildHistogram().Name("holocap_stream_encode_seconds")
                        .Help("Draco encode time per mesh").Register(*registry_).Add({}, buckets);
  send_seconds = &prometheus::BuildHistogram().Name("holocap_stream_send_seconds")
                      .Help("From Publish to the end of the write to one client").Register(*registry_).Add({}, buckets);
}

std::string GatewayMetrics::Serialize() const {
  std::vector<prometheus::MetricFamily> families = registry_->Collect();
  {
    std::lock_guard<std::mutex> lock(extra_mutex_);
    for (const std::weak_ptr<prometheus::Collectable>& weak : extra_) {
      if (const std::shared_ptr<prometheus::Collectable> c = weak.lock()) {
        std::vector<prometheus::MetricFamily> more = c->Collect();
        families.insert(families.end(), std::make_move_iterator(more.begin()), std::make_move_iterator(more.end()));
      }
    }
  }
  return prometheus::TextSerializer().Serialize(families);
}

}  // namespace holocap::server
