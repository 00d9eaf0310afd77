// `holocap gateway --ring NAME [--reader-slot 0] [--port P] ...` (started by the supervisor; hidden
// from --help): the gateway process. Runs the StreamServer (server/gateway/stream_server.h) fed by
// a mesh ring (server/ipc/): each new message is forwarded as it is (frame id, capture time,
// Draco bytes), never decoded or re-encoded. Reads the newest message only (a gateway that falls
// behind skips, counted in the ring's reader record) and stamps its heartbeat in that record at
// least every --heartbeat-ms. Token from HOLOCAP_TOKEN (the supervisor sets it) or --token.
// With --capture-stats-ring it also reads the capture worker's newest counters (server/ipc/
// capture_stats_message.h) on every pass and serves them on GET /metrics (CaptureMetrics).
// SIGINT/SIGTERM close every client with 1001 and exit 0.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>

#include "server/cli/command.h"
#include "server/gateway/capture_metrics.h"
#include "server/gateway/stream_server.h"
#include "server/gateway/web_root.h"
#include "server/ipc/capture_stats_message.h"
#include "server/ipc/mesh_message.h"
#include "server/ipc/shm_ring.h"
#include "server/process/child_process.h"

namespace holocap::server {
namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void OnGatewayStopSignal(int) { g_stop = 1; }

class GatewayCommand final : public Command {
 public:
  explicit GatewayCommand(CLI::App& app)
      : Command(app.add_subcommand("gateway", "Gateway process: stream meshes from a ring (started by supervise)")) {
    subcommand_->group("");  // a role of `holocap supervise`, not for everyday use
    subcommand_->add_option("--ring", ring_, "Mesh ring name (/dev/shm/NAME), created by the supervisor")->required();
    subcommand_->add_option("--reader-slot", reader_slot_, "This reader's record in the ring header")
        ->check(CLI::Range(0, ipc::kMaxRingReaders - 1))
        ->capture_default_str();
    subcommand_->add_option("--port", port_, "TCP port")->capture_default_str();
    subcommand_->add_option("--bind", bind_, "Address to listen on")->capture_default_str();
    subcommand_->add_option("--token", token_, "Stream token (default: $HOLOCAP_TOKEN)");
    subcommand_->add_option("--fps", fps_, "Frames per second announced in the welcome")
        ->check(CLI::Range(0.001, 1000.0))
        ->capture_default_str();
    subcommand_->add_option("--web", web_, "Viewer folder to serve at / (default: web/ of the source tree)");
    subcommand_->add_option("--allow-origin", origins_, "Allowed browser Origin, repeatable");
    subcommand_->add_option("--max-clients", max_clients_, "Most WebSocket clients at once")
        ->check(CLI::Range(1, 4096))
        ->capture_default_str();
    subcommand_->add_option("--heartbeat-ms", heartbeat_ms_, "Heartbeat period")
        ->check(CLI::Range(1, 60000))
        ->capture_default_str();
    subcommand_->add_option("--standby-fd", standby_fd_, "Start as a standby: wait for one byte on this fd first");
    subcommand_->add_option("--capture-stats-ring", capture_stats_ring_,
                            "Capture stats ring (created by the supervisor): serve its counters on /metrics");
  }

  Status Run(const GlobalOptions&) override {
    HOLOCAP_RETURN_IF_ERROR(WatchSupervisor());
    g_stop = 0;
    std::signal(SIGINT, OnGatewayStopSignal);
    std::signal(SIGTERM, OnGatewayStopSignal);
    // A standby (started ahead, so a restart skips process start-up) binds nothing until activated.
    if (!WaitForActivation(standby_fd_, &g_stop)) return OkStatus();
    StreamServerOptions options;
    options.bind_address = bind_;
    options.port = port_;
    options.token = token_;
    if (options.token.empty())
      if (const char* env = std::getenv("HOLOCAP_TOKEN"); env != nullptr) options.token = env;
    if (options.token.empty()) return InvalidArgumentError("gateway: no token; pass --token or set HOLOCAP_TOKEN");
    options.allowed_origins = origins_;
    options.web_root = FindWebRoot(web_);
    options.fps = fps_;
    options.max_clients = max_clients_;
    // The capture counters, before the server can answer a /metrics request.
    std::shared_ptr<CaptureMetrics> capture_metrics;
    std::optional<ipc::ShmRingReader> capture_stats;
    if (!capture_stats_ring_.empty()) {
      Result<ipc::ShmRingReader> r = ipc::ShmRingReader::Attach(capture_stats_ring_, 0);
      if (!r.ok()) return r.status().WithContext("gateway --capture-stats-ring");
      capture_stats = std::move(r).value();
      capture_metrics = std::make_shared<CaptureMetrics>();
      options.extra_metrics.push_back(capture_metrics->registry());
    }
    Result<std::unique_ptr<StreamServer>> started = StreamServer::Start(options);
    if (!started.ok()) return started.status().WithContext("gateway");
    std::unique_ptr<StreamServer> server = std::move(started).value();
    // Attaching stamps the first heartbeat: the port is listening by then.
    Result<ipc::ShmRingReader> attached = ipc::ShmRingReader::Attach(ring_, reader_slot_);
    if (!attached.ok()) return attached.status().WithContext("gateway --ring");
    ipc::ShmRingReader reader = std::move(attached).value();
    spdlog::info("gateway: listening on {}:{}, reading ring {} (reader slot {})", bind_, server->port(), ring_,
                 reader_slot_);

    std::string payload, stats_payload;
    uint64_t bad = 0, bad_stats = 0;
    // The stats ring holds only the newest counters that matter: read the latest one, never wait.
    auto read_capture_stats = [&] {
      if (!capture_stats || !capture_stats->ReadLatest(&stats_payload)) return;
      Result<ipc::CaptureStatsMessage> m = ipc::DecodeCaptureStatsMessage(stats_payload);
      if (m.ok()) {
        capture_metrics->Update(*m, ipc::MonotonicNowNs());
      } else if (++bad_stats <= 5) {
        spdlog::warn("gateway: ring {}: {} (message skipped)", capture_stats_ring_, m.status().ToString());
      }
    };
    read_capture_stats();
    while (!g_stop) {
      reader.WaitForNewer(std::chrono::milliseconds(heartbeat_ms_));
      read_capture_stats();
      if (reader.ReadLatest(&payload)) {
        Result<ipc::MeshMessage> m = ipc::DecodeMeshMessage(payload);
        if (m.ok()) {
          server->Publish(m->mesh, m->texture, m->capture_time_ns, m->frame_id);  // the atlas JPEG, if any
        } else if (++bad <= 5) {
          spdlog::warn("gateway: ring {}: {} (message skipped)", ring_, m.status().ToString());
        }
      }
      reader.Heartbeat();
    }
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
    const StreamServerStats stats = server->stats();
    server->Stop();
    std::printf("holocap gateway: stopped; %llu meshes in, %llu messages sent, %llu dropped (latest-only), ring: "
                "%llu read, %llu skipped, %llu bad\n",
                static_cast<unsigned long long>(stats.frames_in), static_cast<unsigned long long>(stats.frames_out),
                static_cast<unsigned long long>(stats.frames_dropped),
                static_cast<unsigned long long>(reader.reads()), static_cast<unsigned long long>(reader.skipped()),
                static_cast<unsigned long long>(bad));
    std::fflush(stdout);
    return OkStatus();
  }

 private:
  std::string ring_;
  int reader_slot_ = 0;
  uint16_t port_ = 8080;
  std::string bind_ = "127.0.0.1";
  std::string token_;
  double fps_ = 30;
  std::string web_;
  std::vector<std::string> origins_;
  int max_clients_ = 32;
  int heartbeat_ms_ = 100;
  int standby_fd_ = -1;
  std::string capture_stats_ring_;
};

}  // namespace

std::unique_ptr<Command> AddGatewayCommand(CLI::App& app) { return std::make_unique<GatewayCommand>(app); }

}  // namespace holocap::server
