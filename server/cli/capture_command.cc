// `holocap capture --rig RIG [--record SEQ] [--frames N | --seconds S]`: streams every sensor bar
// of a capture rig (rig.yaml with `source:` maps, docs/formats.md), synchronises frame sets and
// optionally records them as a v1 sequence (capture/README.md). A status line per second shows
// the sets, the recorder, and per bar fps, drops and sync offset; sync events are logged as they
// happen. SIGINT/SIGTERM stop cleanly (the recording stays valid).
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <thread>

#include "capture/record/recorder.h"
#include "capture/source/capture_rig.h"
#include "capture/source/source_factory.h"
#include "capture/sync/capture_session.h"
#include "server/cli/command.h"

#ifndef HOLOCAP_SOURCE_DIR
#define HOLOCAP_SOURCE_DIR ""
#endif

namespace holocap::server {
namespace {

std::atomic<bool> g_interrupted{false};
extern "C" void OnCaptureSignal(int) { g_interrupted = true; }

class CaptureCommand final : public Command {
 public:
  explicit CaptureCommand(CLI::App& app)
      : Command(app.add_subcommand("capture", "Stream the rig's sensor bars, synchronise frame sets, optionally record")) {
    subcommand_->add_option("--rig", rig_, "rig.yaml with a source: map per sensor")->required();
    subcommand_->add_option("--record", record_, "Record into this sequence folder (empty or absent)");
    auto* frames = subcommand_->add_option("--frames", frames_, "Stop after N frame sets")->check(CLI::PositiveNumber);
    auto* seconds = subcommand_->add_option("--seconds", seconds_, "Stop after S seconds")->check(CLI::PositiveNumber);
    frames->excludes(seconds);
    subcommand_->add_option("--fps", fps_, "Nominal frame rate of the rig")->check(CLI::Range(0.1, 1000.0))->capture_default_str();
    subcommand_->add_option("--name", name_, "Sequence name (default: the folder's name)");
    subcommand_->add_option("--min-free-mb", min_free_mb_, "Stop recording when the disk has less free space")
        ->check(CLI::NonNegativeNumber)
        ->capture_default_str();
    subcommand_->add_flag("--jpeg", jpeg_, "Record colour as JPEG instead of PNG");
    subcommand_->add_flag("--overwrite", overwrite_, "Allow recording into a non-empty folder");
  }

  Status Run(const GlobalOptions& global) override {
    HOLOCAP_ASSIGN_OR_RETURN(capture::CaptureRig crig, capture::LoadCaptureRig(rig_));
    capture::SourceContext context;
    context.source_dir = HOLOCAP_SOURCE_DIR;
    std::vector<std::unique_ptr<capture::SensorSource>> sources;
    for (size_t i = 0; i < crig.sources.size(); ++i) {
      HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::SensorSource> s,
                               capture::OpenSensorSource(crig.sources[i], crig.rig, static_cast<int>(i), &context));
      sources.push_back(std::move(s));
    }
    capture::CaptureSessionOptions so;
    so.sync.fps = fps_;
    so.max_sets = frames_;
    so.max_seconds = seconds_;
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::CaptureSession> session,
                             capture::CaptureSession::Create(crig.rig, std::move(sources), so));
    std::unique_ptr<capture::Recorder> recorder;
    if (!record_.empty()) {
      capture::SequenceInfo info;
      info.name = name_.empty() ? std::filesystem::path(record_).lexically_normal().filename().string() : name_;
      info.fps = fps_;
      capture::RecorderOptions ro;
      ro.min_free_bytes = static_cast<int64_t>(min_free_mb_ * 1024 * 1024);
      ro.color_jpeg = jpeg_;
      ro.overwrite = overwrite_;
      HOLOCAP_ASSIGN_OR_RETURN(recorder, capture::Recorder::Create(record_, info, crig.rig, ro));
    }
    g_interrupted = false;
    std::signal(SIGINT, OnCaptureSignal);
    std::signal(SIGTERM, OnCaptureSignal);
    std::atomic<bool> done{false};
    std::thread watcher([&] {
      while (!done) {
        if (g_interrupted) session->Stop();
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
    });
    const bool tty = ::isatty(STDERR_FILENO) != 0 && std::getenv("NO_COLOR") == nullptr;
    bool recorder_failure_reported = false;
    int64_t sets = 0, complete = 0;
    capture::CaptureCallbacks cb;
    cb.on_set = [&](capture::SyncedSet&& s) {
      ++sets;
      complete += s.missing.empty() && s.excluded.empty();
      if (recorder) recorder->Submit(std::move(s.set));
    };
    cb.on_event = [&](const capture::SyncEvent& e) {
      if (global.quiet) return;
      if (tty) std::fprintf(stderr, "\n");
      std::fprintf(stderr, "capture: sensor '%s' %s (offset %+.2f ms)\n", crig.rig.sensors[e.bar].id.c_str(),
                   capture::SyncEventName(e.kind), e.offset_ns / 1e6);
    };
    cb.on_stats = [&](const std::vector<capture::BarLiveStats>& bars, int64_t) {
      if (recorder && !recorder->error().ok() && !recorder_failure_reported) {
        recorder_failure_reported = true;
        std::fprintf(stderr, "%scapture: recording stopped: %s (streaming goes on)\n", tty ? "\n" : "",
                     recorder->error().message().c_str());
      }
      if (global.quiet) return;
      std::string line = fmt::format("capture: {} sets ({} complete)", sets, complete);
      if (recorder) {
        const capture::RecorderStats rs = recorder->stats();
        line += fmt::format(", rec {} q{} drop {}{}", rs.acknowledged, rs.queue_depth,
                            rs.dropped_queue_full + rs.dropped_stopped, rs.stopped ? " STOPPED" : "");
      }
      for (const capture::BarLiveStats& b : bars)
        line += fmt::format(" | {} {:.1f}fps drop {} {:+.2f}ms{}", b.id, b.fps, b.missing + b.excluded, b.offset_ns / 1e6,
                            b.state == capture::BarState::kOk ? "" : std::string(" ") + capture::BarStateName(b.state));
      if (tty)
        std::fprintf(stderr, "\r%s\x1b[K", line.c_str());
      else
        std::fprintf(stderr, "%s\n", line.c_str());
    };
    const Status run = session->Run(cb);
    done = true;
    watcher.join();
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
    if (tty && !global.quiet) std::fprintf(stderr, "\n");
    Status rec_status = OkStatus();
    if (recorder) rec_status = recorder->Close();
    // Summary on stdout: one line per bar, machine-readable enough for scripts and tests.
    std::printf("capture: %lld frame sets, %lld complete%s\n", static_cast<long long>(sets),
                static_cast<long long>(complete), g_interrupted ? " (interrupted)" : "");
    for (const capture::BarLiveStats& b : session->Stats())
      std::printf("  %-10s frames %lld missing %lld excluded %lld offset %+.3f ms state %s\n", b.id.c_str(),
                  static_cast<long long>(b.frames), static_cast<long long>(b.missing), static_cast<long long>(b.excluded),
                  b.offset_ns / 1e6, capture::BarStateName(b.state));
    if (recorder) {
      const capture::RecorderStats rs = recorder->stats();
      std::printf("  recorded %lld frame sets into %s (dropped %lld)\n", static_cast<long long>(rs.acknowledged),
                  record_.c_str(), static_cast<long long>(rs.dropped_queue_full + rs.dropped_stopped));
    }
    HOLOCAP_RETURN_IF_ERROR(run);
    return rec_status;
  }

 private:
  std::string rig_;
  std::string record_;
  int64_t frames_ = -1;
  double seconds_ = -1;
  double fps_ = 30.0;
  std::string name_;
  double min_free_mb_ = 0;
  bool jpeg_ = false;
  bool overwrite_ = false;
};

}  // namespace

std::unique_ptr<Command> AddCaptureCommand(CLI::App& app) { return std::make_unique<CaptureCommand>(app); }

}  // namespace holocap::server
