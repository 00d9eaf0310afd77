// `holocap reconstruct-worker --ring NAME [--meshes DIR] [--fps F] [--loop]` (started by the
// supervisor; hidden from --help): the reconstruct process as the producer of a mesh ring. For
// now it replays a `holocap reconstruct` output folder (manifest.json) or the built-in sample
// (server/process/mesh_playlist.h), each mesh Draco-encoded once at start, one ring message per
// frame at the given fps; the live Pipeline will take the playlist's place. A restarted worker
// resumes at the frame after the newest one in the ring, so frame ids keep increasing. It
// stamps the ring's producer heartbeat at least every --heartbeat-ms. SIGINT/SIGTERM: exit 0.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <thread>

#include "server/cli/command.h"
#include "server/gateway/stream_server.h"
#include "server/ipc/mesh_message.h"
#include "server/ipc/shm_ring.h"
#include "server/process/child_process.h"
#include "server/process/mesh_playlist.h"

namespace holocap::server {
namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void OnWorkerStopSignal(int) { g_stop = 1; }

class ReconstructWorkerCommand final : public Command {
 public:
  explicit ReconstructWorkerCommand(CLI::App& app)
      : Command(app.add_subcommand("reconstruct-worker",
                                   "Reconstruct process: publish meshes into a ring (started by supervise)")) {
    subcommand_->group("");
    subcommand_->add_option("--ring", ring_, "Mesh ring name (/dev/shm/NAME), created by the supervisor")->required();
    subcommand_->add_option("--meshes", meshes_, "Mesh folder with manifest.json; default: the built-in sample");
    subcommand_->add_option("--fps", fps_, "Frames per second (default: the manifest's)")
        ->check(CLI::Range(0.0, 1000.0));
    subcommand_->add_flag("--loop", loop_, "Start again after the last mesh (the sample always loops)");
    subcommand_->add_option("--position-bits", position_bits_, "Draco position quantisation bits")
        ->check(CLI::Range(8, 20))
        ->capture_default_str();
    subcommand_->add_option("--heartbeat-ms", heartbeat_ms_, "Heartbeat period")
        ->check(CLI::Range(1, 60000))
        ->capture_default_str();
  }

  Status Run(const GlobalOptions&) override {
    HOLOCAP_RETURN_IF_ERROR(WatchSupervisor());
    g_stop = 0;
    std::signal(SIGINT, OnWorkerStopSignal);
    std::signal(SIGTERM, OnWorkerStopSignal);
    HOLOCAP_ASSIGN_OR_RETURN(const MeshPlaylist list,
                             LoadMeshPlaylist(meshes_, DracoOptions{.position_bits = position_bits_}));
    const double fps = fps_ > 0 ? fps_ : list.fps;
    const bool loop = loop_ || list.sample;

    // Resume after the newest frame in the ring (a restart keeps the ids increasing).
    uint64_t frame_id = 0;
    {
      Result<ipc::ShmRingReader> peek = ipc::ShmRingReader::Attach(ring_, -1);
      if (!peek.ok()) return peek.status().WithContext("reconstruct-worker --ring");
      std::string payload;
      if (peek->ReadLatest(&payload))
        if (Result<ipc::MeshMessage> m = ipc::DecodeMeshMessage(payload); m.ok()) frame_id = m->frame_id + 1;
    }
    Result<ipc::ShmRingProducer> attached = ipc::ShmRingProducer::Attach(ring_);
    if (!attached.ok()) return attached.status().WithContext("reconstruct-worker --ring");
    ipc::ShmRingProducer producer = std::move(attached).value();
    spdlog::info("reconstruct-worker: {} meshes at {:.3g} fps into ring {} (producer generation {}), from frame {}",
                 list.meshes.size(), fps, ring_, producer.generation(), frame_id);

    const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
        std::chrono::duration<double>(1.0 / fps));
    const auto beat = std::chrono::milliseconds(heartbeat_ms_);
    auto next = std::chrono::steady_clock::now();
    uint64_t written = 0;
    ipc::MeshMessage message;
    while (!g_stop) {
      const auto now = std::chrono::steady_clock::now();
      const bool done = !loop && frame_id >= list.meshes.size();
      if (done || now < next) {
        std::this_thread::sleep_for(std::min<std::chrono::steady_clock::duration>(done ? beat : next - now, beat));
        producer.Heartbeat();
        continue;
      }
      message.frame_id = frame_id;
      message.capture_time_ns = RealtimeNowNs();
      message.mesh = list.meshes[frame_id % list.meshes.size()];
      HOLOCAP_RETURN_IF_ERROR(producer.Write(ipc::EncodeMeshMessage(message)));
      ++frame_id;
      ++written;
      next += period;
      if (now - next > 10 * period) next = now + period;  // fell far behind (suspended): do not burst
    }
    std::printf("holocap reconstruct-worker: stopped; %llu meshes written, next frame %llu\n",
                static_cast<unsigned long long>(written), static_cast<unsigned long long>(frame_id));
    std::fflush(stdout);
    return OkStatus();
  }

 private:
  std::string ring_;
  std::string meshes_;
  double fps_ = 0;
  bool loop_ = false;
  int position_bits_ = 12;
  int heartbeat_ms_ = 100;
};

}  // namespace

std::unique_ptr<Command> AddReconstructWorkerCommand(CLI::App& app) {
  return std::make_unique<ReconstructWorkerCommand>(app);
}

}  // namespace holocap::server
