#include "server/process/supervisor.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <fmt/format.h>
#include <netinet/in.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>

#include "capture/source/capture_rig.h"
#include "core/mesh_manifest.h"
#include "server/ipc/frame_set_message.h"
#include "server/ipc/shm_ring.h"
#include "server/process/child_process.h"

namespace holocap::server {
namespace {

using ipc::MonotonicNowNs;
constexpr uint64_t kMs = 1'000'000;

std::string RandomToken() {
  std::random_device rd;
  std::string t;
  for (int i = 0; i < 4; ++i) t += fmt::format("{:08x}", rd());
  return t;
}

// Binds `bind`:`port` once and releases it (port 0: any free one, so a restarted gateway gets the
// same); returns the port. kUnavailable when it is taken, before any child starts.
Result<uint16_t> ReservePort(const std::string& bind, uint16_t port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return UnavailableError(fmt::format("socket: {}", std::strerror(errno)));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(port);
  const int one = 1;
  setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));  // as the gateway binds
  if (inet_pton(AF_INET, bind.c_str(), &addr.sin_addr) != 1) {
    close(fd);
    return InvalidArgumentError(fmt::format("gateway.bind '{}': not an IPv4 address", bind));
  }
  socklen_t len = sizeof(addr);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    const std::string err = std::strerror(errno);
    close(fd);
    return UnavailableError(fmt::format("gateway {}:{}: cannot listen: {} (port in use? set gateway.port or --port "
                                        "to another, or 0 for any)",
                                        bind, port, err));
  }
  close(fd);
  return ntohs(addr.sin_port);
}

enum class ChildState { kBackoff, kStarting, kRunning, kKilled, kStopped };

const char* StateName(ChildState s) {
  switch (s) {
    case ChildState::kBackoff: return "restarting";
    case ChildState::kStarting: return "starting";
    case ChildState::kRunning: return "running";
    case ChildState::kKilled: return "killed";
    case ChildState::kStopped: return "stopped";
  }
  return "?";
}

struct Child {
  std::string name;  // "reconstruct", "gateway" or "capture"
  std::vector<std::string> args;
  std::vector<std::string> env;
  RestartPolicy policy{RestartPolicyOptions{}};
  ChildState state = ChildState::kBackoff;
  pid_t pid = 0;
  uint64_t spawned_ns = 0, ready_ns = 0, restart_at_ns = 0;
  uint64_t failed_ns = 0;  // when the last failure was seen (exit reaped, or hang detected)
  int restarts = 0;
  std::string last_exit;   // "signal 9 (Killed)", "exit 1", "hung: no heartbeat for 1000 ms"
  std::string kill_reason;
  double last_restart_ms = -1;  // failure seen → first heartbeat of the replacement
  std::deque<uint64_t> recent_failures_ns;  // for degraded: >= 5 in 60 s
  // The standby: a second instance started ahead and prepared, waiting on a pipe; a restart
  // activates it instead of starting a process (supervisor.standby).
  pid_t standby_pid = 0;
  int standby_fd = -1;          // write end of its activation pipe
  uint64_t standby_at_ns = 0;   // when to (re)start the standby
};

class SupervisorLoop {
 public:
  SupervisorLoop(const SupervisorConfig& config, std::string log_level)
      : config_(config), log_level_(std::move(log_level)) {}

  Status Run();

 private:
  Status Prepare();
  void Spawn(Child* c, uint64_t now);
  void SpawnStandby(Child* c, uint64_t now);
  bool Activate(Child* c, uint64_t now);
  // The child's last heartbeat: the mesh ring's producer (reconstruct) or reader 0 (gateway), the
  // frame ring's producer (capture); 0 unless stamped by the child's pid.
  uint64_t Heartbeat(const Child& c, const ipc::ShmRingSnapshot& snap, const ipc::ShmRingSnapshot& frames) const;
  ipc::ShmRingSnapshot FrameSnapshot() const { return frame_ring_ ? frame_ring_->Snapshot() : ipc::ShmRingSnapshot{}; }
  void RemoveRings();
  void Reap(uint64_t now);
  void Check(uint64_t now);
  std::string HealthState(uint64_t now) const;
  nlohmann::json HealthJson(uint64_t now) const;
  void WriteStatus(uint64_t now, bool force);
  void Shutdown();

  SupervisorConfig config_;
  std::string log_level_;
  std::string exe_, ring_name_, token_;
  bool printed_token_ = false;
  std::optional<ipc::ShmRing> ring_;
  // capture (config_.capture_enabled()): the frame ring capture → reconstruct and the capture stats
  // ring capture → gateway.
  std::string frame_ring_name_, stats_ring_name_;
  uint64_t frame_slot_bytes_ = 0;
  std::optional<ipc::ShmRing> frame_ring_, stats_ring_;
  std::vector<Child> children_;
  uint64_t started_ns_ = 0, last_status_ns_ = 0, last_watchdog_ns_ = 0, watchdog_usec_ = 0;
  bool ready_sent_ = false;
  std::string last_health_;
};

Status SupervisorLoop::Prepare() {
  HOLOCAP_ASSIGN_OR_RETURN(exe_, SelfExecutable());
  ring_name_ = config_.ring_name.empty() ? fmt::format("holocap-{}-meshes", getpid()) : config_.ring_name;
  if (!config_.token.empty()) {
    token_ = config_.token;
  } else if (const char* env = std::getenv("HOLOCAP_TOKEN"); env != nullptr && env[0] != '\0') {
    token_ = env;
  } else {
    token_ = RandomToken();
    printed_token_ = true;
  }
  HOLOCAP_ASSIGN_OR_RETURN(config_.port, ReservePort(config_.bind, config_.port));
  double fps = config_.fps;
  if (fps <= 0 && !config_.meshes.empty()) {
    std::filesystem::path manifest = config_.meshes;
    if (std::filesystem::is_directory(manifest)) manifest /= "manifest.json";
    Result<MeshManifest> m = ReadMeshManifest(manifest.string());
    if (!m.ok()) return m.status().WithContext(config_.file + ": reconstruct.meshes");
    fps = m->fps;
  }
  if (fps <= 0 && config_.reconstruct_from_capture()) fps = config_.capture_fps;
  if (fps <= 0) fps = 30;

  Result<ipc::ShmRing> ring =
      ipc::ShmRing::Create(ring_name_, {.slot_bytes = config_.ring_slot_bytes, .slot_count = config_.ring_slots});
  if (!ring.ok()) return ring.status().WithContext(config_.file + ": ring");
  ring_ = std::move(ring).value();
  if (config_.capture_enabled()) {
    // Read here once so a broken rig fails at start (naming file:line) instead of in a restart loop.
    Result<capture::CaptureRig> rig = capture::LoadCaptureRig(config_.capture_rig);
    if (!rig.ok()) return rig.status().WithContext(config_.file + ": capture.rig");
    const std::string stem = config_.ring_name.empty() ? fmt::format("holocap-{}", getpid()) : config_.ring_name;
    frame_ring_name_ = stem + "-frames";
    stats_ring_name_ = stem + "-capture-stats";
    frame_slot_bytes_ = config_.frame_slot_bytes ? config_.frame_slot_bytes : ipc::MaxFrameSetMessageBytes(rig->rig);
    Result<ipc::ShmRing> frames =
        ipc::ShmRing::Create(frame_ring_name_, {.slot_bytes = frame_slot_bytes_, .slot_count = config_.frame_slots});
    if (!frames.ok()) return frames.status().WithContext(config_.file + ": capture (frame ring)");
    frame_ring_ = std::move(frames).value();
    Result<ipc::ShmRing> stats = ipc::ShmRing::Create(stats_ring_name_, {.slot_bytes = 64 << 10, .slot_count = 4});
    if (!stats.ok()) return stats.status().WithContext(config_.file + ": capture (stats ring)");
    stats_ring_ = std::move(stats).value();
  }

  const std::vector<std::string> global = {"--log-level", log_level_};
  Child rec{.name = "reconstruct", .policy = RestartPolicy(config_.restart)};
  rec.args = global;
  for (const std::string& a :
       {std::string("reconstruct-worker"), std::string("--ring"), ring_name_, std::string("--heartbeat-ms"),
        std::to_string(config_.heartbeat_ms), std::string("--position-bits"), std::to_string(config_.position_bits),
        std::string("--fps"), fmt::format("{}", fps)})
    rec.args.push_back(a);
  if (!config_.meshes.empty()) {
    rec.args.push_back("--meshes");
    rec.args.push_back(config_.meshes);
  }
  if (!config_.sequence.empty()) {
    rec.args.push_back("--sequence");
    rec.args.push_back(config_.sequence);
    // A frame may take longer than a heartbeat on PoCL; the worker's own stall limit is then the
    // hang detector (its heartbeat thread stops), set to the start timeout.
    rec.args.push_back("--stall-ms");
    rec.args.push_back(std::to_string(config_.start_timeout_ms));
    if (!config_.pipeline_config.empty()) {
      rec.args.push_back("--pipeline-config");
      rec.args.push_back(config_.pipeline_config);
    }
  }
  if (config_.reconstruct_from_capture()) {
    rec.args.push_back("--capture-ring");
    rec.args.push_back(frame_ring_name_);
    rec.args.push_back("--rig");
    rec.args.push_back(config_.capture_rig);
    rec.args.push_back("--stall-ms");  // as for sequence: a frame may take longer than a heartbeat
    rec.args.push_back(std::to_string(config_.start_timeout_ms));
    if (!config_.pipeline_config.empty()) {
      rec.args.push_back("--pipeline-config");
      rec.args.push_back(config_.pipeline_config);
    }
  }
  if (!config_.sequence.empty() || config_.reconstruct_from_capture()) {  // the Pipeline: the atlas or not
    rec.args.push_back("--texture");
    rec.args.push_back(config_.texture ? "true" : "false");
    rec.args.push_back("--texture-quality");
    rec.args.push_back(std::to_string(config_.texture_quality));
    if (config_.max_triangles > 0) {
      rec.args.push_back("--max-triangles");
      rec.args.push_back(std::to_string(config_.max_triangles));
    }
  }
  if (config_.loop) rec.args.push_back("--loop");

  Child gw{.name = "gateway", .policy = RestartPolicy(config_.restart)};
  gw.args = global;
  for (const std::string& a :
       {std::string("gateway"), std::string("--ring"), ring_name_, std::string("--reader-slot"), std::string("0"),
        std::string("--port"), std::to_string(config_.port), std::string("--bind"), config_.bind,
        std::string("--heartbeat-ms"), std::to_string(config_.heartbeat_ms), std::string("--fps"),
        fmt::format("{}", fps), std::string("--max-clients"), std::to_string(config_.max_clients)})
    gw.args.push_back(a);
  if (!config_.web.empty()) {
    gw.args.push_back("--web");
    gw.args.push_back(config_.web);
  }
  for (const std::string& o : config_.allow_origins) {
    gw.args.push_back("--allow-origin");
    gw.args.push_back(o);
  }
  if (config_.capture_enabled()) {
    gw.args.push_back("--capture-stats-ring");
    gw.args.push_back(stats_ring_name_);
  }
  gw.env.push_back("HOLOCAP_TOKEN=" + token_);  // not on the command line, where ps shows it
  children_.push_back(std::move(rec));
  children_.push_back(std::move(gw));
  if (config_.capture_enabled()) {
    Child cap{.name = "capture", .policy = RestartPolicy(config_.restart)};
    cap.args = global;
    for (const std::string& a :
         {std::string("capture-worker"), std::string("--rig"), config_.capture_rig, std::string("--frame-ring"),
          frame_ring_name_, std::string("--stats-ring"), stats_ring_name_, std::string("--fps"),
          fmt::format("{}", config_.capture_fps), std::string("--stats-interval-ms"),
          std::to_string(config_.capture_stats_interval_ms), std::string("--heartbeat-ms"),
          std::to_string(config_.heartbeat_ms), std::string("--stall-ms"),
          // The capture loop reports progress at least every stats interval; sources may take a
          // moment to start (an Aravis connect).
          std::to_string(std::max({config_.heartbeat_timeout_ms, 3 * config_.capture_stats_interval_ms, 2000}))})
      cap.args.push_back(a);
    children_.push_back(std::move(cap));
  }

  const std::string host = config_.bind == "0.0.0.0" ? "127.0.0.1" : config_.bind;
  std::printf("holocap supervise: ring %s (%u slots x %llu bytes); children reconstruct, gateway%s\n",
              ring_name_.c_str(), config_.ring_slots, static_cast<unsigned long long>(config_.ring_slot_bytes),
              config_.capture_enabled() ? ", capture" : "");
  if (config_.capture_enabled())
    std::printf("holocap supervise: capture from %s: frame ring %s (%u slots x %llu bytes), stats ring %s\n",
                config_.capture_rig.c_str(), frame_ring_name_.c_str(), config_.frame_slots,
                static_cast<unsigned long long>(frame_slot_bytes_), stats_ring_name_.c_str());
  std::printf("holocap supervise: viewer http://%s:%u/%s  stream ws://%s:%u/stream  status /status  metrics /metrics\n",
              host.c_str(), config_.port, printed_token_ ? ("#token=" + token_).c_str() : "", host.c_str(),
              config_.port);
  std::fflush(stdout);
  return OkStatus();
}

void SupervisorLoop::SpawnStandby(Child* c, uint64_t now) {
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) {
    spdlog::warn("supervise: {} standby: pipe: {}", c->name, std::strerror(errno));
    c->standby_at_ns = now + 1000 * kMs;
    return;
  }
  if (fds[0] == kActivationFd) {  // dup2(3, 3) would keep close-on-exec
    const int moved = fcntl(fds[0], F_DUPFD_CLOEXEC, kActivationFd + 1);
    close(fds[0]);
    fds[0] = moved;
  }
  std::vector<std::string> args = c->args;
  args.push_back("--standby-fd");
  args.push_back(std::to_string(kActivationFd));
  Result<pid_t> pid = SpawnChild(exe_, args, c->env, fds[0]);
  close(fds[0]);
  if (!pid.ok()) {
    close(fds[1]);
    spdlog::warn("supervise: {} standby: {}", c->name, pid.status().ToString());
    c->standby_at_ns = now + 1000 * kMs;
    return;
  }
  c->standby_pid = *pid;
  c->standby_fd = fds[1];
  spdlog::debug("supervise: {} standby started (pid {})", c->name, c->standby_pid);
}

bool SupervisorLoop::Activate(Child* c, uint64_t now) {
  if (c->standby_pid <= 0) return false;
  const char go = 'g';
  const bool ok = write(c->standby_fd, &go, 1) == 1;
  close(c->standby_fd);
  c->standby_fd = -1;
  if (!ok) {  // it died meanwhile; Reap will see it
    c->standby_pid = 0;
    return false;
  }
  c->pid = c->standby_pid;
  c->standby_pid = 0;
  c->state = ChildState::kStarting;
  c->spawned_ns = now;
  c->kill_reason.clear();
  c->standby_at_ns = now;  // a new standby once this one runs (Check)
  spdlog::info("supervise: activated the {} standby (pid {})", c->name, c->pid);
  return true;
}

void SupervisorLoop::Spawn(Child* c, uint64_t now) {
  if (Activate(c, now)) return;
  Result<pid_t> pid = SpawnChild(exe_, c->args, c->env);
  if (!pid.ok()) {
    spdlog::error("supervise: {}: {}; retrying", c->name, pid.status().ToString());
    c->state = ChildState::kBackoff;
    c->restart_at_ns = now + static_cast<uint64_t>(c->policy.OnFailure(std::chrono::milliseconds(0)).count()) * kMs +
                       100 * kMs;
    return;
  }
  c->pid = *pid;
  c->state = ChildState::kStarting;
  c->spawned_ns = now;
  c->kill_reason.clear();
  spdlog::info("supervise: started {} (pid {})", c->name, c->pid);
}

uint64_t SupervisorLoop::Heartbeat(const Child& c, const ipc::ShmRingSnapshot& snap,
                                   const ipc::ShmRingSnapshot& frames) const {
  if (c.name == "capture") return frames.producer_pid == c.pid ? frames.producer_heartbeat_ns : 0;
  if (c.name == "reconstruct") return snap.producer_pid == c.pid ? snap.producer_heartbeat_ns : 0;
  return snap.readers[0].pid == c.pid ? snap.readers[0].heartbeat_ns : 0;
}

void SupervisorLoop::Reap(uint64_t now) {
  for (;;) {
    int status = 0;
    const pid_t pid = waitpid(-1, &status, WNOHANG);
    if (pid <= 0) return;
    for (Child& c : children_) {
      if (pid == c.standby_pid) {
        spdlog::warn("supervise: {} standby (pid {}) ended: {}; another in 1 s", c.name, pid,
                     DescribeWaitStatus(status));
        if (c.standby_fd >= 0) close(c.standby_fd);
        c.standby_fd = -1;
        c.standby_pid = 0;
        c.standby_at_ns = now + 1000 * kMs;
        continue;
      }
      if (c.pid != pid) continue;
      const std::string how = DescribeWaitStatus(status);
      c.last_exit = c.kill_reason.empty() ? how : c.kill_reason + "; " + how;
      const bool was_killed = c.state == ChildState::kKilled;
      if (!was_killed) c.failed_ns = now;
      const uint64_t healthy_for_ns = c.ready_ns && c.failed_ns > c.ready_ns ? c.failed_ns - c.ready_ns : 0;
      const auto delay = c.policy.OnFailure(std::chrono::milliseconds(healthy_for_ns / kMs));
      c.pid = 0;
      c.ready_ns = 0;
      c.state = ChildState::kBackoff;
      c.restart_at_ns = now + static_cast<uint64_t>(delay.count()) * kMs;
      c.recent_failures_ns.push_back(now);
      ++c.restarts;
      spdlog::warn("supervise: {} (pid {}) ended: {}; restart #{} in {} ms", c.name, pid, c.last_exit, c.restarts,
                   delay.count());
    }
  }
}

void SupervisorLoop::Check(uint64_t now) {
  const ipc::ShmRingSnapshot snap = ring_->Snapshot();
  const ipc::ShmRingSnapshot frames = FrameSnapshot();
  for (Child& c : children_) {
    switch (c.state) {
      case ChildState::kBackoff:
        if (now >= c.restart_at_ns) Spawn(&c, now);
        break;
      case ChildState::kStarting: {
        const uint64_t hb = Heartbeat(c, snap, frames);
        if (hb >= c.spawned_ns && hb != 0) {
          c.state = ChildState::kRunning;
          c.ready_ns = hb;
          if (c.failed_ns) {
            c.last_restart_ms = static_cast<double>(hb - c.failed_ns) / 1e6;
            spdlog::info("supervise: {} (pid {}) up again, first heartbeat {:.1f} ms after the failure", c.name,
                         c.pid, c.last_restart_ms);
          } else {
            spdlog::info("supervise: {} (pid {}) up", c.name, c.pid);
          }
        } else if (now - c.spawned_ns > static_cast<uint64_t>(config_.start_timeout_ms) * kMs) {
          c.kill_reason = fmt::format("no first heartbeat within {} ms", config_.start_timeout_ms);
          spdlog::warn("supervise: {} (pid {}): {}; SIGKILL", c.name, c.pid, c.kill_reason);
          kill(c.pid, SIGKILL);
          c.state = ChildState::kKilled;
          c.failed_ns = now;
        }
        break;
      }
      case ChildState::kRunning: {
        const uint64_t hb = Heartbeat(c, snap, frames);
        if (hb < now && now - hb > static_cast<uint64_t>(config_.heartbeat_timeout_ms) * kMs) {
          c.kill_reason = fmt::format("hung: no heartbeat for {} ms", (now - hb) / kMs);
          spdlog::warn("supervise: {} (pid {}) {}; SIGKILL", c.name, c.pid, c.kill_reason);
          kill(c.pid, SIGKILL);
          c.state = ChildState::kKilled;
          c.failed_ns = now;
        }
        break;
      }
      case ChildState::kKilled:
      case ChildState::kStopped:
        break;
    }
    // The standby starts once the active child runs, so it never competes with its start-up.
    if (config_.standby && c.state == ChildState::kRunning && c.standby_pid == 0 && now >= c.standby_at_ns)
      SpawnStandby(&c, now);
    while (!c.recent_failures_ns.empty() && now - c.recent_failures_ns.front() > 60'000 * kMs)
      c.recent_failures_ns.pop_front();
  }
}

std::string SupervisorLoop::HealthState(uint64_t) const {
  bool all_running = true, flapping = false;
  for (const Child& c : children_) {
    all_running &= c.state == ChildState::kRunning;
    flapping |= c.recent_failures_ns.size() >= 5;
  }
  if (!ready_sent_) return "starting";
  if (!all_running || flapping) return "degraded";
  return "ok";
}

nlohmann::json SupervisorLoop::HealthJson(uint64_t now) const {
  const ipc::ShmRingSnapshot snap = ring_->Snapshot();
  const ipc::ShmRingSnapshot frames = FrameSnapshot();
  nlohmann::json children = nlohmann::json::array();
  for (const Child& c : children_) {
    const uint64_t hb = Heartbeat(c, snap, frames);
    children.push_back({{"name", c.name},
                        {"state", StateName(c.state)},
                        {"pid", c.pid},
                        {"standby_pid", c.standby_pid > 0 ? nlohmann::json(c.standby_pid) : nlohmann::json(nullptr)},
                        {"restarts", c.restarts},
                        {"failures_last_60s", c.recent_failures_ns.size()},
                        {"last_exit", c.last_exit.empty() ? nlohmann::json(nullptr) : nlohmann::json(c.last_exit)},
                        {"last_restart_ms", c.last_restart_ms < 0 ? nlohmann::json(nullptr) : nlohmann::json(c.last_restart_ms)},
                        {"heartbeat_age_ms", hb && hb <= now ? nlohmann::json((now - hb) / kMs) : nlohmann::json(nullptr)}});
  }
  auto ring_json = [](const std::string& name, uint32_t slots, uint64_t slot_bytes, const ipc::ShmRingSnapshot& s) {
    nlohmann::json readers = nlohmann::json::array();
    for (int i = 0; i < ipc::kMaxRingReaders; ++i) {
      if (s.readers[i].pid == 0) continue;
      readers.push_back({{"slot", i},
                         {"pid", s.readers[i].pid},
                         {"reads", s.readers[i].reads},
                         {"skipped", s.readers[i].skipped},
                         {"torn_retries", s.readers[i].torn_retries}});
    }
    return nlohmann::json{{"name", name},
                          {"slots", slots},
                          {"slot_bytes", slot_bytes},
                          {"written", s.write_index},
                          {"producer_generation", s.producer_generation},
                          {"abandoned_writes", s.abandoned_writes},
                          {"readers", readers}};
  };
  nlohmann::json rings = nlohmann::json::array({ring_json(ring_name_, config_.ring_slots, config_.ring_slot_bytes, snap)});
  if (frame_ring_) rings.push_back(ring_json(frame_ring_name_, config_.frame_slots, frame_slot_bytes_, frames));
  if (stats_ring_) rings.push_back(ring_json(stats_ring_name_, 4, 64 << 10, stats_ring_->Snapshot()));
  return {{"format", "holocap-supervisor-status"},
          {"version", 1},
          {"state", HealthState(now)},
          {"pid", getpid()},
          {"uptime_s", static_cast<double>(now - started_ns_) / 1e9},
          {"port", config_.port},
          {"children", children},
          {"rings", rings}};
}

void SupervisorLoop::WriteStatus(uint64_t now, bool force) {
  const std::string state = HealthState(now);
  if (state != last_health_) {
    spdlog::info("supervise: health {}", state);
    std::printf("holocap supervise: health %s\n", HealthJson(now).dump().c_str());
    std::fflush(stdout);
    last_health_ = state;
    sd_notifyf(0, "STATUS=%s", state.c_str());
    force = true;
  }
  if (config_.status_file.empty()) return;
  if (!force && now - last_status_ns_ < static_cast<uint64_t>(config_.status_interval_ms) * kMs) return;
  last_status_ns_ = now;
  const std::string tmp = config_.status_file + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << HealthJson(now).dump() << "\n";
    if (!out) {
      spdlog::warn("supervise: cannot write {} (check supervisor.status_file)", tmp);
      return;
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, config_.status_file, ec);
  if (ec) spdlog::warn("supervise: cannot rename {} → {}: {}", tmp, config_.status_file, ec.message());
}

void SupervisorLoop::Shutdown() {
  sd_notify(0, "STOPPING=1");
  spdlog::info("supervise: stopping the children");
  // The gateway first, so clients see 1001 before the meshes stop.
  for (auto it = children_.rbegin(); it != children_.rend(); ++it) {
    if (it->pid > 0) kill(it->pid, SIGTERM);
    if (it->standby_fd >= 0) close(it->standby_fd);  // EOF: the standby exits 0
    it->standby_fd = -1;
  }
  // Standbys are waited for like the rest, by their pid.
  std::vector<Child> standbys;
  for (Child& c : children_) {
    if (c.standby_pid <= 0) continue;
    kill(c.standby_pid, SIGTERM);
    standbys.push_back(Child{.name = c.name + " standby", .pid = c.standby_pid});
    c.standby_pid = 0;
  }
  for (Child& c : standbys) children_.push_back(std::move(c));
  const uint64_t deadline = MonotonicNowNs() + static_cast<uint64_t>(config_.stop_timeout_ms) * kMs;
  for (;;) {
    bool any = false;
    for (Child& c : children_) {
      if (c.pid <= 0) continue;
      int status = 0;
      const pid_t r = waitpid(c.pid, &status, WNOHANG);
      if (r == c.pid || (r < 0 && errno == ECHILD)) {
        spdlog::info("supervise: {} (pid {}) stopped: {}", c.name, c.pid, r == c.pid ? DescribeWaitStatus(status) : "gone");
        c.pid = 0;
        c.state = ChildState::kStopped;
        continue;
      }
      any = true;
      if (MonotonicNowNs() > deadline) {
        spdlog::warn("supervise: {} (pid {}) ignored SIGTERM for {} ms; SIGKILL", c.name, c.pid, config_.stop_timeout_ms);
        kill(c.pid, SIGKILL);
        waitpid(c.pid, &status, 0);
        c.pid = 0;
        c.state = ChildState::kStopped;
      }
    }
    if (!any) break;
    usleep(10'000);
  }
}

void SupervisorLoop::RemoveRings() {
  if (ring_) ipc::ShmRing::Remove(ring_name_);
  if (frame_ring_) ipc::ShmRing::Remove(frame_ring_name_);
  if (stats_ring_) ipc::ShmRing::Remove(stats_ring_name_);
  ring_.reset();
  frame_ring_.reset();
  stats_ring_.reset();
}

Status SupervisorLoop::Run() {
  // Block the signals we wait for; the children get them unblocked (SpawnChild).
  sigset_t set, old;
  sigemptyset(&set);
  for (int sig : {SIGTERM, SIGINT, SIGCHLD}) sigaddset(&set, sig);
  sigprocmask(SIG_BLOCK, &set, &old);
  Status prepared = Prepare();
  if (!prepared.ok()) {
    sigprocmask(SIG_SETMASK, &old, nullptr);
    RemoveRings();
    return prepared;
  }
  started_ns_ = MonotonicNowNs();
  if (sd_watchdog_enabled(0, &watchdog_usec_) <= 0) watchdog_usec_ = 0;
  bool stop = false;
  while (!stop) {
    const uint64_t now = MonotonicNowNs();
    Reap(now);
    Check(now);
    if (!ready_sent_ && std::all_of(children_.begin(), children_.end(),
                                    [](const Child& c) { return c.state == ChildState::kRunning; })) {
      ready_sent_ = true;
      sd_notify(0, "READY=1");
      spdlog::info("supervise: all children up ({:.0f} ms); READY=1", static_cast<double>(now - started_ns_) / 1e6);
    }
    if (watchdog_usec_ && (now - last_watchdog_ns_) / 1000 >= watchdog_usec_ / 2) {
      sd_notify(0, "WATCHDOG=1");
      last_watchdog_ns_ = now;
    }
    WriteStatus(now, false);
    timespec tick{0, 20 * 1'000'000};  // SIGCHLD wakes us at once
    siginfo_t info;
    const int sig = sigtimedwait(&set, &info, &tick);
    if (sig == SIGTERM || sig == SIGINT) {
      spdlog::info("supervise: {} received", sig == SIGTERM ? "SIGTERM" : "SIGINT");
      stop = true;
    }
  }
  Shutdown();
  const uint64_t now = MonotonicNowNs();
  last_health_ = "stopped";
  if (!config_.status_file.empty()) {
    nlohmann::json j = HealthJson(now);
    j["state"] = "stopped";
    std::ofstream(config_.status_file + ".tmp", std::ios::trunc) << j.dump() << "\n";
    std::error_code ec;
    std::filesystem::rename(config_.status_file + ".tmp", config_.status_file, ec);
  }
  RemoveRings();
  // A second SIGTERM/SIGINT during the shutdown is pending: consume it before unblocking, or it
  // would kill us now with the default action instead of the exit 0 below.
  timespec zero{0, 0};
  while (sigtimedwait(&set, nullptr, &zero) > 0) {
  }
  sigprocmask(SIG_SETMASK, &old, nullptr);
  int total = 0;
  for (const Child& c : children_) total += c.restarts;
  std::printf("holocap supervise: stopped; %d restarts\n", total);
  std::fflush(stdout);
  return OkStatus();
}

}  // namespace

Status RunSupervisor(const SupervisorConfig& config, const std::string& log_level) {
  HOLOCAP_RETURN_IF_ERROR(config.Validate());
  SupervisorLoop loop(config, log_level);
  return loop.Run();
}

}  // namespace holocap::server
