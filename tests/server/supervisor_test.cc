// The supervisor as a studio runs it (`holocap supervise --config`): config errors name the file,
// line and key; the restart backoff; sd_notify READY/WATCHDOG/STOPPING on a test NOTIFY_SOCKET
// (reliability.md §8.7); and the kill -9 trials of issue #8 (§8.6, G10): the gateway and the
// reconstruct worker are each killed 20 times while a WebSocket client streams; each comes back
// within 2 s (kill → the replacement's first heartbeat in the ring), the client reconnects and
// resumes with increasing frame ids, and neither the supervisor nor the other child dies. A
// SIGSTOPped (hung) child is killed after the heartbeat timeout and replaced.
#include <fcntl.h>
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <optional>
#include <regex>
#include <thread>

#include "server/gateway/atlas_jpeg.h"
#include "server/gateway/draco_mesh_codec.h"
#include "server/gateway/stream_header.h"
#include "server/ipc/shm_ring.h"
#include "server/process/restart_policy.h"
#include "server/process/supervisor_config.h"
#include "server/server_test_support.h"
#include "support/test_env.h"


namespace holocap::server {
namespace {

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using namespace std::chrono_literals;
using ::testing::HasSubstr;

constexpr char kToken[] = "supervisor-test-token";

using test_support::FreePort;
using test_support::SupervisorProcess;

// A /stream client with this test's token.
class StreamClient : public test_support::StreamClient {
 public:
  explicit StreamClient(uint16_t port) : test_support::StreamClient(port, kToken) {}
};

std::string TestConfig(const std::string& ring, uint16_t port, const std::filesystem::path& status_file) {
  return fmt::format(R"(format: holocap-serve
version: 1
ring: {{name: {}, slot_bytes: 1048576, slots: 4}}
reconstruct: {{fps: 30}}
gateway: {{port: {}, token: {}}}
supervisor:
  heartbeat_ms: 50
  heartbeat_timeout_ms: 1000
  start_timeout_ms: 15000
  min_uptime_ms: 200
  status_file: {}
  status_interval_ms: 100
)",
                     ring, port, kToken, status_file.string());
}

std::string RingName(const char* tag) { return fmt::format("holocap-test-{}-{}", tag, getpid()); }

// Waits until both children of the ring have stamped heartbeats.
std::optional<ipc::ShmRing> WaitForChildren(const std::string& ring_name, std::chrono::milliseconds limit) {
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < deadline) {
    Result<ipc::ShmRing> ring = ipc::ShmRing::Open(ring_name);
    if (ring.ok()) {
      const ipc::ShmRingSnapshot s = ring->Snapshot();
      if (s.producer_pid > 0 && s.readers[0].pid > 0 && s.write_index > 0) return std::move(ring).value();
    }
    std::this_thread::sleep_for(20ms);
  }
  return std::nullopt;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

TEST(SupervisorConfigTest, DemoConfigLoadsAndErrorsNameFileLineAndKey) {
  ASSERT_OK_AND_ASSIGN(const SupervisorConfig demo,
                       LoadSupervisorConfig((holocap::testing::SourceDir() / "configs/serve/demo.yaml").string()));
  EXPECT_EQ(demo.port, 8080);
  EXPECT_EQ(demo.bind, "127.0.0.1");
  EXPECT_EQ(demo.ring_slots, 8u);
  EXPECT_TRUE(demo.texture);
  EXPECT_EQ(demo.max_triangles, 50000);

  holocap::testing::ScratchDir dir("holocap-supervisor-config");
  auto error_for = [&](const std::string& text) {
    holocap::testing::WriteFile(dir / "bad.yaml", text);
    return LoadSupervisorConfig((dir / "bad.yaml").string()).status();
  };
  const Status typo = error_for("format: holocap-serve\ngateway:\n  prot: 80\n");
  EXPECT_EQ(typo.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(typo.message(), HasSubstr("bad.yaml:3:"));
  EXPECT_THAT(typo.message(), HasSubstr("gateway.prot"));
  EXPECT_THAT(typo.message(), HasSubstr("port"));  // the list of expected keys
  const Status type = error_for("format: holocap-serve\nsupervisor:\n  heartbeat_ms: often\n");
  EXPECT_THAT(type.message(), HasSubstr("bad.yaml:3:"));
  EXPECT_THAT(type.message(), HasSubstr("supervisor.heartbeat_ms"));
  const Status range = error_for("format: holocap-serve\ngateway: {port: 70000}\n");
  EXPECT_THAT(range.message(), HasSubstr("gateway.port"));
  EXPECT_THAT(range.message(), HasSubstr("0 picks a free port"));
  const Status timeout = error_for("supervisor: {heartbeat_ms: 500, heartbeat_timeout_ms: 600}\n");
  EXPECT_THAT(timeout.message(), HasSubstr("at least twice heartbeat_ms"));
  const Status quality = error_for("format: holocap-serve\nreconstruct:\n  texture_quality: 101\n");
  EXPECT_THAT(quality.message(), HasSubstr("bad.yaml:3:"));
  EXPECT_THAT(quality.message(), HasSubstr("reconstruct.texture_quality"));
  const Status budget = error_for("format: holocap-serve\nreconstruct: {max_triangles: -5}\n");
  EXPECT_THAT(budget.message(), HasSubstr("reconstruct.max_triangles"));
  EXPECT_THAT(budget.message(), HasSubstr("50000"));
  const Status format = error_for("format: holocap-sequence\n");
  EXPECT_THAT(format.message(), HasSubstr("holocap-serve"));
  EXPECT_EQ(LoadSupervisorConfig((dir / "missing.yaml").string()).status().code(), StatusCode::kNotFound);
}

TEST(RestartPolicyTest, RestartsAtOnceAfterAHealthyRunAndBacksOffOnQuickFailures) {
  RestartPolicy p({.backoff_ms = 100, .backoff_max_ms = 500, .min_uptime_ms = 1000});
  EXPECT_EQ(p.OnFailure(5000ms).count(), 0);  // first failure
  EXPECT_EQ(p.OnFailure(10ms).count(), 100);  // quick failures in a row double
  EXPECT_EQ(p.OnFailure(0ms).count(), 200);
  EXPECT_EQ(p.OnFailure(999ms).count(), 400);
  EXPECT_EQ(p.OnFailure(0ms).count(), 500);   // capped
  EXPECT_EQ(p.OnFailure(0ms).count(), 500);
  EXPECT_EQ(p.consecutive_failures(), 6);
  EXPECT_EQ(p.OnFailure(1000ms).count(), 0);  // a healthy run resets
  EXPECT_EQ(p.consecutive_failures(), 1);
}

TEST(SupervisorTest, SendsReadyWatchdogAndStoppingToNotifySocket) {
  holocap::testing::ScratchDir dir("holocap-supervisor-notify");
  const std::string socket_path = (dir / "notify.sock").string();
  const int fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  ASSERT_GE(fd, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::snprintf(addr.sun_path, sizeof(addr.sun_path), "%s", socket_path.c_str());
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0) << std::strerror(errno);
  timeval tv{0, 100'000};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));

  const std::string ring = RingName("notify");
  holocap::testing::WriteFile(dir / "serve.yaml", TestConfig(ring, FreePort(), dir / "status.json"));
  constexpr int kWatchdogUsec = 400'000;
  SupervisorProcess sup(dir / "serve.yaml", dir.path(),
                        {"NOTIFY_SOCKET=" + socket_path, fmt::format("WATCHDOG_USEC={}", kWatchdogUsec)});
  ASSERT_GT(sup.pid(), 0);

  std::vector<std::pair<std::string, std::chrono::steady_clock::time_point>> messages;
  auto receive_until = [&](const std::string& wanted, std::chrono::milliseconds limit) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < deadline) {
      char buf[512];
      const ssize_t n = recv(fd, buf, sizeof(buf), 0);
      if (n <= 0) continue;
      messages.emplace_back(std::string(buf, static_cast<size_t>(n)), std::chrono::steady_clock::now());
      if (messages.back().first.find(wanted) != std::string::npos) return true;
    }
    return false;
  };
  ASSERT_TRUE(receive_until("READY=1", 20000ms)) << sup.Logs();
  const auto ready_at = messages.back().second;
  // READY=1 comes only once both children heartbeat: the ring exists and both pids are there.
  ASSERT_OK_AND_ASSIGN(ipc::ShmRing opened, ipc::ShmRing::Open(ring));
  EXPECT_GT(opened.Snapshot().producer_pid, 0);
  EXPECT_GT(opened.Snapshot().readers[0].pid, 0);
  while (std::chrono::steady_clock::now() - ready_at < 1500ms) receive_until("\x01", 100ms);
  std::vector<std::chrono::steady_clock::time_point> pings;
  for (const auto& [m, t] : messages)
    if (m.find("WATCHDOG=1") != std::string::npos) pings.push_back(t);
  ASSERT_GE(pings.size(), 4u) << "WATCHDOG=1 every WATCHDOG_USEC/2 (200 ms) expected";
  double max_gap_ms = 0;
  for (size_t i = 1; i < pings.size(); ++i)
    max_gap_ms = std::max(max_gap_ms, std::chrono::duration<double, std::milli>(pings[i] - pings[i - 1]).count());
  std::printf("sd_notify: READY=1, %zu WATCHDOG=1 in 1.5 s, largest gap %.1f ms (WATCHDOG_USEC %d us)\n", pings.size(),
              max_gap_ms, kWatchdogUsec);
  EXPECT_LT(max_gap_ms, kWatchdogUsec / 1000.0) << "systemd would have fired the watchdog";

  ASSERT_TRUE(sup.Alive());
  kill(sup.pid(), SIGTERM);
  EXPECT_TRUE(receive_until("STOPPING=1", 5000ms));
  const std::optional<int> status = sup.Stop();
  ASSERT_TRUE(status.has_value()) << "did not exit after SIGTERM";
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << sup.Logs();
  EXPECT_EQ(ipc::ShmRing::Open(ring).status().code(), StatusCode::kNotFound) << "the ring was not removed";
  const nlohmann::json health = nlohmann::json::parse(holocap::testing::ReadFile(dir / "status.json"));
  EXPECT_EQ(health["state"], "stopped");
  close(fd);
}

// `holocap serve --config` runs the supervisor, with --port and --token overriding the config;
// a broken config fails with exit 1 and names the file and line.
TEST(SupervisorTest, ServeWithConfigRunsTheSupervisedProcesses) {
  holocap::testing::ScratchDir dir("holocap-supervisor-serve");
  holocap::testing::WriteFile(dir / "broken.yaml", "format: holocap-serve\nring: {slots: 1}\n");
  const std::string bin = (holocap::testing::BinaryDir() / "bin/holocap").string();
  const std::string cmd = "timeout 30 " + bin + " serve --config " + (dir / "broken.yaml").string() + " 2>" +
                          (dir / "err").string();
  const int rc = std::system(cmd.c_str());
  EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 1) << rc;
  EXPECT_THAT(holocap::testing::ReadFile(dir / "err"), HasSubstr("broken.yaml:2:"));
  EXPECT_THAT(holocap::testing::ReadFile(dir / "err"), HasSubstr("ring.slots"));

  // A taken port fails at once, before any child starts, with a hint.
  {
    net::io_context ioc;
    tcp::acceptor taken(ioc, tcp::endpoint(net::ip::make_address("127.0.0.1"), 0));
    holocap::testing::WriteFile(dir / "taken.yaml", TestConfig(RingName("taken"), taken.local_endpoint().port(),
                                                               dir / "taken.json"));
    const std::string taken_cmd = "timeout 30 " + bin + " serve --config " + (dir / "taken.yaml").string() + " 2>" +
                                  (dir / "taken.err").string() + " >/dev/null";
    const int taken_rc = std::system(taken_cmd.c_str());
    EXPECT_TRUE(WIFEXITED(taken_rc) && WEXITSTATUS(taken_rc) == 1) << taken_rc;
    EXPECT_THAT(holocap::testing::ReadFile(dir / "taken.err"), HasSubstr("port in use"));
  }

  const std::string ring_name = RingName("serve");
  const uint16_t port = FreePort();
  // The config names another port and token; the command line wins.
  std::string config = TestConfig(ring_name, 1, dir / "status.json");
  config = std::regex_replace(config, std::regex(kToken), "not-the-token");
  holocap::testing::WriteFile(dir / "serve.yaml", config);
  SupervisorProcess serve(dir / "serve.yaml", dir.path(), {},
                          {"--port", std::to_string(port), "--token", kToken}, "serve");
  ASSERT_TRUE(WaitForChildren(ring_name, 20000ms).has_value()) << serve.Logs();
  StreamClient client(port);
  ASSERT_TRUE(client.Join()) << serve.Logs();
  EXPECT_TRUE(client.NextFrameId().has_value());
  EXPECT_THAT(serve.Logs(), HasSubstr(fmt::format("ws://127.0.0.1:{}/stream", port)));
  const std::optional<int> status = serve.Stop();
  ASSERT_TRUE(status.has_value());
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << serve.Logs();
}

// The reconstruct worker on the real Pipeline (reconstruct.sequence), textured as the shipped serve
// configs run it: a 2-frame simulated take of the small studio is reconstructed in the worker
// process, simplified to the live budget and textured; the client decodes the subject (CesiumMan,
// about 1.5 m tall) with its corner UVs from the stream, and the atlas JPEG after it.
TEST(SupervisorTest, ReconstructWorkerStreamsPipelineMeshesOfASequence) {
  holocap::testing::ScratchDir dir("holocap-supervisor-pipeline");
  const std::string bin = (holocap::testing::BinaryDir() / "bin/holocap").string();
  const std::string seq = (dir / "seq").string();
  const std::string simulate = bin + " -q simulate --rig " +
                               (holocap::testing::SourceDir() / "configs/rig/studio8-small.yaml").string() +
                               " --subject cesiumman --frames 2 --out " + seq;
  ASSERT_EQ(std::system(simulate.c_str()), 0);
  const std::string ring_name = RingName("pipeline");
  const uint16_t port = FreePort();
  std::string config = TestConfig(ring_name, port, dir / "status.json");
  config = std::regex_replace(config, std::regex("reconstruct: \\{fps: 30\\}"),
                              "reconstruct: {sequence: " + seq + ", loop: false, texture: true, max_triangles: 20000}");
  config = std::regex_replace(config, std::regex("start_timeout_ms: 15000"), "start_timeout_ms: 300000");
  config = std::regex_replace(config, std::regex("slot_bytes: 1048576"), "slot_bytes: 4194304");  // demo.yaml's
  ASSERT_THAT(config, HasSubstr("sequence: "));
  holocap::testing::WriteFile(dir / "serve.yaml", config);
  SupervisorProcess sup(dir / "serve.yaml", dir.path());
  std::optional<ipc::ShmRing> ring;
  const auto deadline = std::chrono::steady_clock::now() + 280s;
  while (std::chrono::steady_clock::now() < deadline && sup.Alive()) {
    if (!ring) {
      Result<ipc::ShmRing> opened = ipc::ShmRing::Open(ring_name);
      if (opened.ok()) ring = std::move(opened).value();
    }
    if (ring && ring->Snapshot().write_index >= 2) break;
    std::this_thread::sleep_for(50ms);
  }
  ASSERT_TRUE(ring && ring->Snapshot().write_index >= 2) << sup.Logs();
  StreamClient client(port);
  ASSERT_TRUE(client.Join()) << sup.Logs();
  // The ring holds both frames, but the gateway may not have read frame 1 yet when the client
  // joins: it offers its newest (frame 0 or 1), and frame 1 follows within the read timeout.
  std::string message;
  std::optional<uint64_t> id;
  for (int i = 0; i < 3 && (!id || *id < 1); ++i) {
    id = client.NextFrameId(&message);
    ASSERT_TRUE(id.has_value()) << sup.Logs();
  }
  EXPECT_EQ(*id, 1u);  // the last frame of the take reaches the client
  ASSERT_OK_AND_ASSIGN(const StreamHeader h, DecodeStreamHeader(message));
  ASSERT_OK_AND_ASSIGN(const TriangleMesh mesh,
                       DecodeDracoMesh(std::string_view(message).substr(kStreamHeaderBytes, h.geometry_bytes)));
  EXPECT_GT(mesh.vertices.size(), 500u);
  EXPECT_LE(mesh.triangles.size(), 20000u) << "reconstruct.max_triangles";
  EXPECT_GT(mesh.triangles.size(), 10000u);
  ASSERT_EQ(mesh.corner_uvs.size(), 3 * mesh.triangles.size()) << "a textured .drc carries corner UVs";
  for (const Eigen::Vector2f& uv : mesh.corner_uvs)
    ASSERT_TRUE(uv.x() >= 0 && uv.x() <= 1 && uv.y() >= 0 && uv.y() <= 1) << uv.transpose();
  EXPECT_TRUE(mesh.colors.empty()) << "no vertex colour beside the atlas";
  ASSERT_GT(h.texture_bytes, 0u);
  ASSERT_OK_AND_ASSIGN(const ColorImage atlas,
                       DecodeAtlasJpeg(std::string_view(message).substr(kStreamHeaderBytes + h.geometry_bytes)));
  EXPECT_GE(atlas.width(), 256);
  EXPECT_EQ(atlas.width(), atlas.height());
  std::printf("textured frame: %zu triangles, .drc %u bytes, atlas %dx%d JPEG %u bytes\n", mesh.triangles.size(),
              h.geometry_bytes, atlas.width(), atlas.height(), h.texture_bytes);
  float lo = 1e9f, hi = -1e9f;
  for (const Eigen::Vector3f& v : mesh.vertices) {
    lo = std::min(lo, v.y());
    hi = std::max(hi, v.y());
  }
  EXPECT_GT(hi - lo, 1.0f) << "the subject's height (+Y up)";
  EXPECT_LT(hi - lo, 2.5f);
  EXPECT_EQ(ring->Snapshot().producer_generation, 1u) << "the worker restarted:\n" << sup.Logs();
  const std::optional<int> status = sup.Stop();
  ASSERT_TRUE(status.has_value());
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << sup.Logs();
}

TEST(SupervisorTest, KillNineGatewayAndReconstruct20TimesEach) {
  constexpr int kTrials = 20;
  holocap::testing::ScratchDir dir("holocap-supervisor-kill");
  const std::string ring_name = RingName("kill");
  const uint16_t port = FreePort();
  holocap::testing::WriteFile(dir / "serve.yaml", TestConfig(ring_name, port, dir / "status.json"));
  SupervisorProcess sup(dir / "serve.yaml", dir.path());
  ASSERT_GT(sup.pid(), 0);
  std::optional<ipc::ShmRing> ring = WaitForChildren(ring_name, 20000ms);
  ASSERT_TRUE(ring.has_value()) << sup.Logs();

  auto client = std::make_unique<StreamClient>(port);
  ASSERT_TRUE(client->Join()) << sup.Logs();
  std::optional<uint64_t> first = client->NextFrameId();
  ASSERT_TRUE(first.has_value());
  uint64_t last_id = *first;

  // Waits until `pred(snapshot)` holds; returns it, or nullopt after `limit`.
  auto wait_for = [&](auto pred, std::chrono::milliseconds limit) -> std::optional<ipc::ShmRingSnapshot> {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (std::chrono::steady_clock::now() < deadline) {
      const ipc::ShmRingSnapshot s = ring->Snapshot();
      if (pred(s)) return s;
      std::this_thread::sleep_for(1ms);
    }
    return std::nullopt;
  };
  // The restart policy restarts at once after a healthy run of min_uptime_ms (200 in TestConfig);
  // and the next kill waits until the supervisor's standby for `child` is prepared (its process
  // name says so), as it would be in a studio, where kills are not seconds apart.
  auto let_it_run = [&](uint64_t first_heartbeat_ns, const std::string& child) {
    while (ipc::MonotonicNowNs() < first_heartbeat_ns + 250'000'000ull) std::this_thread::sleep_for(10ms);
    const auto deadline = std::chrono::steady_clock::now() + 20s;
    while (std::chrono::steady_clock::now() < deadline) {
      const nlohmann::json health =
          nlohmann::json::parse(holocap::testing::ReadFile(dir / "status.json"), nullptr, false);
      if (health.is_object())
        for (const nlohmann::json& c : health["children"])
          if (c["name"] == child && c["standby_pid"].is_number()) {
            const std::string comm =
                holocap::testing::ReadFile(fmt::format("/proc/{}/comm", c["standby_pid"].get<int>()));
            if (comm.rfind("holocap-standby", 0) == 0) return;
          }
      std::this_thread::sleep_for(20ms);
    }
    ADD_FAILURE() << "no prepared " << child << " standby within 20 s\n" << sup.Logs();
  };

  std::vector<double> gateway_ms, reconstruct_ms;
  let_it_run(0, "gateway");
  let_it_run(0, "reconstruct");
  for (int trial = 0; trial < kTrials; ++trial) {
    const ipc::ShmRingSnapshot before = ring->Snapshot();
    const int64_t gateway = before.readers[0].pid;
    const uint64_t t_kill = ipc::MonotonicNowNs();
    ASSERT_EQ(kill(static_cast<pid_t>(gateway), SIGKILL), 0);
    const std::optional<ipc::ShmRingSnapshot> after = wait_for(
        [&](const ipc::ShmRingSnapshot& s) {
          return s.readers[0].pid != gateway && s.readers[0].pid != 0 && s.readers[0].heartbeat_ns > t_kill;
        },
        10000ms);
    ASSERT_TRUE(after.has_value()) << "gateway trial " << trial << ": no new gateway\n" << sup.Logs();
    gateway_ms.push_back(static_cast<double>(after->readers[0].heartbeat_ns - t_kill) / 1e6);
    EXPECT_LE(gateway_ms.back(), 2000.0) << "gateway trial " << trial;
    // The client reconnects and resumes with a newer frame.
    client = std::make_unique<StreamClient>(port);
    bool joined = false;
    for (int attempt = 0; attempt < 100 && !joined; ++attempt) {
      joined = client->Join();
      if (!joined) {
        client = std::make_unique<StreamClient>(port);
        std::this_thread::sleep_for(20ms);
      }
    }
    ASSERT_TRUE(joined) << "gateway trial " << trial << ": cannot reconnect";
    const std::optional<uint64_t> id = client->NextFrameId();
    ASSERT_TRUE(id.has_value()) << "gateway trial " << trial;
    EXPECT_GT(*id, last_id) << "gateway trial " << trial;
    last_id = *id;
    // Nothing else died.
    ASSERT_TRUE(sup.Alive()) << sup.Logs();
    EXPECT_EQ(after->producer_pid, before.producer_pid) << "the reconstruct worker died too";
    EXPECT_EQ(after->producer_generation, before.producer_generation);
    let_it_run(after->readers[0].heartbeat_ns, "gateway");
  }

  for (int trial = 0; trial < kTrials; ++trial) {
    const ipc::ShmRingSnapshot before = ring->Snapshot();
    const int64_t worker = before.producer_pid;
    const uint64_t t_kill = ipc::MonotonicNowNs();
    ASSERT_EQ(kill(static_cast<pid_t>(worker), SIGKILL), 0);
    const std::optional<ipc::ShmRingSnapshot> after = wait_for(
        [&](const ipc::ShmRingSnapshot& s) {
          return s.producer_generation > before.producer_generation && s.producer_pid != worker &&
                 s.producer_heartbeat_ns > t_kill;
        },
        10000ms);
    ASSERT_TRUE(after.has_value()) << "reconstruct trial " << trial << ": no new worker\n" << sup.Logs();
    reconstruct_ms.push_back(static_cast<double>(after->producer_heartbeat_ns - t_kill) / 1e6);
    EXPECT_LE(reconstruct_ms.back(), 2000.0) << "reconstruct trial " << trial;
    // The same connection keeps streaming, with ids still increasing (the worker resumes after
    // the newest frame in the ring).
    std::optional<uint64_t> id;
    for (int i = 0; i < 200 && !(id && *id > last_id); ++i) {
      const std::optional<uint64_t> next = client->NextFrameId();
      ASSERT_TRUE(next.has_value()) << "reconstruct trial " << trial << ": the stream broke";
      ASSERT_GT(*next, last_id) << "reconstruct trial " << trial << ": frame ids went backwards";
      id = next;
    }
    last_id = *id;
    ASSERT_TRUE(sup.Alive()) << sup.Logs();
    EXPECT_EQ(ring->Snapshot().readers[0].pid, before.readers[0].pid) << "the gateway died too";
    let_it_run(after->producer_heartbeat_ns, "reconstruct");
  }

  std::printf("kill -9 x %d: gateway restart (kill → first heartbeat) median %.1f ms, max %.1f ms\n", kTrials,
              Median(gateway_ms), *std::max_element(gateway_ms.begin(), gateway_ms.end()));
  std::printf("kill -9 x %d: reconstruct restart (kill → first heartbeat) median %.1f ms, max %.1f ms\n", kTrials,
              Median(reconstruct_ms), *std::max_element(reconstruct_ms.begin(), reconstruct_ms.end()));

  // The health file counts the restarts (status_interval_ms 100).
  std::this_thread::sleep_for(300ms);
  const nlohmann::json health = nlohmann::json::parse(holocap::testing::ReadFile(dir / "status.json"));
  for (const nlohmann::json& c : health["children"]) {
    EXPECT_EQ(c["restarts"], kTrials) << c.dump();
    EXPECT_EQ(c["state"], "running") << c.dump();
  }
  const std::optional<int> status = sup.Stop();
  ASSERT_TRUE(status.has_value());
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << sup.Logs();
}

TEST(SupervisorTest, HungChildIsKilledAfterTheHeartbeatTimeoutAndReplaced) {
  holocap::testing::ScratchDir dir("holocap-supervisor-hang");
  const std::string ring_name = RingName("hang");
  holocap::testing::WriteFile(dir / "serve.yaml", TestConfig(ring_name, FreePort(), dir / "status.json"));
  SupervisorProcess sup(dir / "serve.yaml", dir.path());
  std::optional<ipc::ShmRing> ring = WaitForChildren(ring_name, 20000ms);
  ASSERT_TRUE(ring.has_value()) << sup.Logs();
  for (bool gateway : {false, true}) {
    const ipc::ShmRingSnapshot before = ring->Snapshot();
    const int64_t pid = gateway ? before.readers[0].pid : before.producer_pid;
    ASSERT_EQ(kill(static_cast<pid_t>(pid), SIGSTOP), 0);
    const uint64_t t_stop = ipc::MonotonicNowNs();
    // Its last heartbeat: the timeout counts from there.
    const ipc::ShmRingSnapshot stopped = ring->Snapshot();
    const uint64_t last_beat = gateway ? stopped.readers[0].heartbeat_ns : stopped.producer_heartbeat_ns;
    std::optional<double> replaced_ms;
    const auto deadline = std::chrono::steady_clock::now() + 10s;
    while (!replaced_ms && std::chrono::steady_clock::now() < deadline) {
      const ipc::ShmRingSnapshot s = ring->Snapshot();
      const int64_t now_pid = gateway ? s.readers[0].pid : s.producer_pid;
      const uint64_t hb = gateway ? s.readers[0].heartbeat_ns : s.producer_heartbeat_ns;
      if (now_pid != pid && hb > t_stop) replaced_ms = static_cast<double>(hb - last_beat) / 1e6;
      std::this_thread::sleep_for(5ms);
    }
    ASSERT_TRUE(replaced_ms.has_value()) << sup.Logs();
    std::printf("SIGSTOP %s: replaced %.1f ms after its last heartbeat (heartbeat_timeout_ms 1000)\n",
                gateway ? "gateway" : "reconstruct", *replaced_ms);
    EXPECT_GE(*replaced_ms, 1000.0);  // not before the timeout
    EXPECT_LE(*replaced_ms, 1000.0 + 2000.0);
    EXPECT_THAT(sup.Logs(), HasSubstr("hung: no heartbeat"));
    EXPECT_NE(kill(static_cast<pid_t>(pid), 0), 0) << "the hung child was not killed";
  }
  ASSERT_TRUE(sup.Alive());
  const std::optional<int> status = sup.Stop();
  ASSERT_TRUE(status.has_value());
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << sup.Logs();
}

}  // namespace
}  // namespace holocap::server
