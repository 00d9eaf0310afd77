// The gateway's HTTP + WebSocket server (Boost.Beast on one Asio thread): the viewer's static
// files, GET /status (JSON), GET /metrics (Prometheus text), and the mesh stream on the
// WebSocket path /stream (docs/stream-protocol.md: hello with token → welcome → one binary HCM1
// message per mesh).
//
// Queue policy (reliability.md §4, "reconstruct → each client"): each client holds at most the
// message being written plus the newest one waiting (NewestOnly); a newer mesh replaces the
// waiting one and counts a drop. A slow client therefore never holds more than 2 frames and never
// delays the others, since writes are asynchronous and the frame bytes are shared, not copied.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<StreamServer> server,
//                            StreamServer::Start({.port = 8080, .token = token, .web_root = "web"}));
//   server->Publish(drc, NowNs());
//   server->Stop();
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"
#include "server/gateway/draco_mesh_codec.h"

namespace prometheus {
class Collectable;
}  // namespace prometheus

namespace holocap::server {

// WebSocket close codes the gateway sends (RFC 6455 §7.4.1; docs/stream-protocol.md).
inline constexpr uint16_t kCloseGoingAway = 1001;      // server shutting down
inline constexpr uint16_t kCloseProtocolError = 1002;  // malformed frame (Beast)
inline constexpr uint16_t kCloseUnsupportedData = 1003;  // a binary message from the client
inline constexpr uint16_t kCloseInvalidUtf8 = 1007;    // text that is not UTF-8 (Beast)
inline constexpr uint16_t kClosePolicy = 1008;         // bad or missing hello, wrong token, hello timeout, rate
inline constexpr uint16_t kCloseTooBig = 1009;         // an inbound message over the limit (Beast)

struct StreamServerOptions {
  std::string bind_address = "127.0.0.1";  // loopback by default; "0.0.0.0" exposes it
  uint16_t port = 8080;                    // 0: any free port (see StreamServer::port())
  std::string token;                       // required; the hello's token must equal it
  // Exact Origin values allowed on the WebSocket upgrade (e.g. "https://studio.example:8443").
  // Empty: http://127.0.0.1:PORT, http://localhost:PORT and http://[::1]:PORT. A request
  // without Origin (a non-browser client) is allowed; it still needs the token.
  std::vector<std::string> allowed_origins;
  std::string web_root;                    // folder served at /; empty: no static files
  double fps = 30.0;                       // announced in the welcome
  int max_clients = 32;                    // WebSocket connections, hello phase included
  size_t max_inbound_message_bytes = 64 * 1024;  // client → server (control only)
  size_t max_request_header_bytes = 8 * 1024;
  std::chrono::milliseconds handshake_timeout{5000};  // HTTP request, upgrade, and the hello
  std::chrono::milliseconds idle_timeout{30000};      // no data from the client; a ping at half
  int max_control_messages_per_second = 20;
  // A client whose current mesh message has not been written for this long (it stopped reading)
  // is disconnected; its queue never exceeds 2 frames meanwhile.
  std::chrono::milliseconds slow_client_timeout{5000};
  // More metrics for GET /metrics after the stream's own (the gateway's CaptureMetrics). Held
  // weakly.
  std::vector<std::weak_ptr<prometheus::Collectable>> extra_metrics;

  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct StreamServerStats {
  uint64_t frames_in = 0;        // Publish calls
  uint64_t frames_out = 0;       // mesh messages fully written, all clients
  uint64_t frames_dropped = 0;   // replaced while waiting (latest-only)
  uint64_t bytes_sent = 0;
  int clients = 0;               // streaming (past the hello)
  int max_held_frames = 0;       // the most frames any one client has held (in flight + waiting)
  uint64_t rejected = 0;         // connections refused or closed for token, origin, limits, protocol
};

class StreamServer {
 public:
  // Binds and starts the server thread. kInvalidArgument for bad options; kUnavailable when the
  // address cannot be bound (port in use: pick another --port, or 0 for any).
  static Result<std::unique_ptr<StreamServer>> Start(const StreamServerOptions& options);
  ~StreamServer();  // Stop()
  StreamServer(const StreamServer&) = delete;
  StreamServer& operator=(const StreamServer&) = delete;

  uint16_t port() const;

  // Sends `mesh` to every streaming client as the next frame (thread-safe, does not block on
  // clients). capture_time_ns: CLOCK_REALTIME ns when the mesh was ready. Returns its frame_id.
  uint64_t Publish(const DracoMesh& mesh, uint64_t capture_time_ns);
  // The same with the producer's frame_id (the gateway process forwards ids from the mesh ring, so
  // they keep increasing across a gateway restart); later Publish calls continue after it.
  uint64_t Publish(const DracoMesh& mesh, uint64_t capture_time_ns, uint64_t frame_id);
  // The same with the atlas JPEG (server/gateway/atlas_jpeg.h) after the geometry: the header's
  // texture_bytes is its length (0 when empty: per-vertex colour).
  uint64_t Publish(const DracoMesh& mesh, std::string_view texture_jpeg, uint64_t capture_time_ns, uint64_t frame_id);
  // Records one Draco encode duration in the holocap_stream_encode_seconds histogram.
  void RecordEncodeSeconds(double seconds);

  StreamServerStats stats() const;
  // The /status JSON.
  std::string StatusJson() const;

  // Closes every client with 1001 and stops the thread. Idempotent.
  void Stop();

  struct Impl;

 private:
  explicit StreamServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// CLOCK_REALTIME in ns since the Unix epoch (the header's capture_time_ns).
uint64_t RealtimeNowNs();

}  // namespace holocap::server
