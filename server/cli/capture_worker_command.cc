// `holocap capture-worker --rig RIG --frame-ring NAME --stats-ring NAME [--fps F] ...` (started by
// the supervisor; hidden from --help): the capture process (style.md §4). Runs a CaptureSession
// (capture/sync/capture_session.h) over the rig's `source:` maps (replay:, sim:, aravis:, usb:)
// and publishes
// - every synchronised frame set into the frame ring, one server/ipc/frame_set_message per set
//   (the producer overwrites the oldest slot and never waits for the reconstruct worker);
// - its live counters (per bar frames, missing, excluded, fps, sync offset, state, source health)
//   into the capture stats ring every --stats-interval-ms, one server/ipc/capture_stats_message,
//   which the gateway serves on GET /metrics. A restarted worker adds the last published totals,
//   so the counters keep growing across its restarts; frame ids resume after the newest in the ring.
// The frame ring's producer heartbeat is stamped every --heartbeat-ms while the session's loop
// makes progress; a loop stuck longer than --stall-ms stops the heartbeats, so the supervisor
// sees a wedged driver as a hang. With --standby-fd it loads the rig and waits to be activated
// (devices are opened only then, so a standby never competes with the active worker for a camera).
// When every source has ended (a replay without loop) it keeps heartbeating and publishing the
// final counters. SIGINT/SIGTERM: exit 0; a source error: exit 1 (the supervisor restarts it).
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <thread>

#include "capture/source/capture_rig.h"
#include "capture/source/source_factory.h"
#include "capture/sync/capture_session.h"
#include "server/cli/command.h"
#include "server/gateway/stream_server.h"
#include "server/ipc/capture_stats_message.h"
#include "server/ipc/frame_set_message.h"
#include "server/ipc/shm_ring.h"
#include "server/process/child_process.h"

#ifndef HOLOCAP_SOURCE_DIR
#define HOLOCAP_SOURCE_DIR ""
#endif

namespace holocap::server {
namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void OnCaptureWorkerStopSignal(int) { g_stop = 1; }

class CaptureWorkerCommand final : public Command {
 public:
  explicit CaptureWorkerCommand(CLI::App& app)
      : Command(app.add_subcommand("capture-worker",
                                   "Capture process: publish frame sets and counters into rings (started by supervise)")) {
    subcommand_->group("");
    subcommand_->add_option("--rig", rig_, "rig.yaml with a source: map per sensor")->required();
    subcommand_->add_option("--frame-ring", frame_ring_, "Frame ring name (/dev/shm/NAME), created by the supervisor")
        ->required();
    subcommand_->add_option("--stats-ring", stats_ring_, "Capture stats ring name, created by the supervisor")
        ->required();
    subcommand_->add_option("--fps", fps_, "Nominal frame rate of the rig")
        ->check(CLI::Range(0.1, 1000.0))
        ->capture_default_str();
    subcommand_->add_option("--stats-interval-ms", stats_interval_ms_, "How often the counters are published")
        ->check(CLI::Range(10, 60000))
        ->capture_default_str();
    subcommand_->add_option("--heartbeat-ms", heartbeat_ms_, "Heartbeat period")
        ->check(CLI::Range(1, 60000))
        ->capture_default_str();
    subcommand_->add_option("--stall-ms", stall_ms_, "Stop heartbeats when the capture loop is stuck this long")
        ->check(CLI::Range(1, 3600000))
        ->capture_default_str();
    subcommand_->add_option("--standby-fd", standby_fd_,
                            "Start as a standby: load the rig, then wait for one byte on this fd before opening the "
                            "sources and attaching to the rings");
  }

  Status Run(const GlobalOptions&) override {
    HOLOCAP_RETURN_IF_ERROR(WatchSupervisor());
    g_stop = 0;
    std::signal(SIGINT, OnCaptureWorkerStopSignal);
    std::signal(SIGTERM, OnCaptureWorkerStopSignal);
    HOLOCAP_ASSIGN_OR_RETURN(const capture::CaptureRig crig, capture::LoadCaptureRig(rig_));
    const uint64_t max_message = ipc::MaxFrameSetMessageBytes(crig.rig);
    if (!WaitForActivation(standby_fd_, &g_stop)) return OkStatus();

    capture::SourceContext context;
    context.source_dir = HOLOCAP_SOURCE_DIR;
    std::vector<std::unique_ptr<capture::SensorSource>> sources;
    for (size_t i = 0; i < crig.sources.size(); ++i) {
      Result<std::unique_ptr<capture::SensorSource>> s =
          capture::OpenSensorSource(crig.sources[i], crig.rig, static_cast<int>(i), &context);
      if (!s.ok()) return s.status().WithContext("capture-worker --rig " + rig_);
      sources.push_back(std::move(s).value());
    }
    capture::CaptureSessionOptions so;
    so.sync.fps = fps_;
    so.stats_interval_s = stats_interval_ms_ / 1000.0;
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::CaptureSession> session,
                             capture::CaptureSession::Create(crig.rig, std::move(sources), so));

    // The previous worker's last counters and frame id, before this one writes anything.
    ipc::CaptureStatsMessage base;
    {
      Result<ipc::ShmRingReader> peek = ipc::ShmRingReader::Attach(stats_ring_, -1);
      if (!peek.ok()) return peek.status().WithContext("capture-worker --stats-ring");
      std::string payload;
      if (peek->ReadLatest(&payload))
        if (Result<ipc::CaptureStatsMessage> m = ipc::DecodeCaptureStatsMessage(payload); m.ok()) base = *m;
    }
    uint64_t frame_id = 0;
    {
      Result<ipc::ShmRingReader> peek = ipc::ShmRingReader::Attach(frame_ring_, -1);
      if (!peek.ok()) return peek.status().WithContext("capture-worker --frame-ring");
      std::string payload;
      if (peek->ReadLatest(&payload))
        if (Result<ipc::FrameSetMessage> m = ipc::DecodeFrameSetMessage(payload); m.ok()) frame_id = m->frame_id + 1;
    }
    Result<ipc::ShmRingProducer> stats_attached = ipc::ShmRingProducer::Attach(stats_ring_);
    if (!stats_attached.ok()) return stats_attached.status().WithContext("capture-worker --stats-ring");
    ipc::ShmRingProducer stats_producer = std::move(stats_attached).value();
    Result<ipc::ShmRingProducer> attached = ipc::ShmRingProducer::Attach(frame_ring_);  // the first heartbeat
    if (!attached.ok()) return attached.status().WithContext("capture-worker --frame-ring");
    ipc::ShmRingProducer producer = std::move(attached).value();
    const uint64_t slot_bytes = producer.ring().slot_bytes();
    if (max_message > slot_bytes)
      spdlog::warn("capture-worker: a full frame set of this rig takes {} bytes, the frame ring's slot holds {}: "
                   "sets that large will fail (raise capture.frame_slot_bytes, or 0 to size it from the rig)",
                   max_message, slot_bytes);
    spdlog::info("capture-worker: {} bars from {} into frame ring {} (generation {}, {} byte slots), from frame {}",
                 crig.rig.sensors.size(), rig_, frame_ring_, producer.generation(), slot_bytes, frame_id);

    std::atomic<uint64_t> progress_ns{ipc::MonotonicNowNs()};
    std::atomic<bool> done{false};
    std::thread beater([&] {
      while (!done.load()) {
        if (g_stop) session->Stop();
        if (ipc::MonotonicNowNs() - progress_ns.load() < static_cast<uint64_t>(stall_ms_) * 1'000'000ull) {
          producer.Heartbeat();
          stats_producer.Heartbeat();
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(heartbeat_ms_));
      }
    });

    uint64_t published = 0;
    Status result = OkStatus();
    auto publish_stats = [&](const std::vector<capture::BarLiveStats>& bars, int64_t sets) {
      ipc::CaptureStatsMessage m;
      m.sets = static_cast<uint64_t>(sets);
      m.published = published;
      m.generation = producer.generation();
      m.monotonic_ns = ipc::MonotonicNowNs();
      m.bars = bars;
      if (Status s = stats_producer.Write(ipc::EncodeCaptureStatsMessage(ipc::AddCaptureTotals(base, std::move(m))));
          !s.ok())
        spdlog::warn("capture-worker: stats ring {}: {}", stats_ring_, s.ToString());
    };
    ipc::FrameSetMessage message;
    std::string payload;
    int64_t sets_seen = 0;
    capture::CaptureCallbacks cb;
    cb.on_set = [&](capture::SyncedSet&& s) {
      progress_ns = ipc::MonotonicNowNs();
      ++sets_seen;
      if (!result.ok()) return;
      message.frame_id = frame_id;
      message.capture_time_ns = RealtimeNowNs();
      message.set = std::move(s.set);
      message.missing = std::move(s.missing);
      message.excluded = std::move(s.excluded);
      const uint64_t bytes = ipc::FrameSetMessageBytes(message);
      if (bytes > slot_bytes) {
        result = InvalidArgumentError(fmt::format(
            "capture-worker: frame set {} is a {} byte message, the frame ring's slot holds {} bytes (raise "
            "capture.frame_slot_bytes, or 0 to size it from the rig)",
            frame_id, bytes, slot_bytes));
        session->Stop();
        return;
      }
      ipc::EncodeFrameSetMessage(message, &payload);
      result = producer.Write(payload);
      if (!result.ok()) {
        session->Stop();
        return;
      }
      ++frame_id;
      ++published;
    };
    cb.on_event = [&](const capture::SyncEvent& e) {
      spdlog::info("capture-worker: sensor '{}' {} (offset {:+.2f} ms)", crig.rig.sensors[e.bar].id,
                   capture::SyncEventName(e.kind), e.offset_ns / 1e6);
    };
    cb.on_stats = [&](const std::vector<capture::BarLiveStats>& bars, int64_t sets) {
      progress_ns = ipc::MonotonicNowNs();
      publish_stats(bars, sets);
    };
    Status run = session->Run(cb);
    if (run.ok()) run = result;
    if (run.ok() && !g_stop) {
      // Every source ended: keep the worker up (a restart would only replay again) with its final counters.
      spdlog::info("capture-worker: every source ended after {} frame sets; idle", sets_seen);
      while (!g_stop) {
        progress_ns = ipc::MonotonicNowNs();
        publish_stats(session->Stats(), sets_seen);
        std::this_thread::sleep_for(std::chrono::milliseconds(stats_interval_ms_));
      }
    }
    done = true;
    beater.join();
    std::printf("holocap capture-worker: stopped; %lld frame sets, %llu published, next frame %llu\n",
                static_cast<long long>(sets_seen), static_cast<unsigned long long>(published),
                static_cast<unsigned long long>(frame_id));
    std::fflush(stdout);
    return run;
  }

 private:
  std::string rig_, frame_ring_, stats_ring_;
  double fps_ = 30.0;
  int stats_interval_ms_ = 500;
  int heartbeat_ms_ = 100;
  int stall_ms_ = 5000;
  int standby_fd_ = -1;
};

}  // namespace

std::unique_ptr<Command> AddCaptureWorkerCommand(CLI::App& app) { return std::make_unique<CaptureWorkerCommand>(app); }

}  // namespace holocap::server
