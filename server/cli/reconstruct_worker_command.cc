// `holocap reconstruct-worker --ring NAME [--meshes DIR | --sequence SEQ] [--fps F] [--loop]`
// (started by the supervisor; hidden from --help): the reconstruct process as the producer of a
// mesh ring, one ring message (server/ipc/mesh_message.h) per frame, at most --fps.
// - Replay (default): a `holocap reconstruct` output folder (manifest.json) or the built-in sample
//   (server/process/mesh_playlist.h), each mesh Draco-encoded once at start.
// - --sequence SEQ: the real non-rigid Pipeline (server/pipeline.h) on each frame set of a
//   recorded sequence, its output mesh Draco-encoded per frame. With --texture true the
//   Pipeline's OutputStage bakes the atlas, the .drc carries the corner UVs (TEX_COORD, no vertex
//   colour) and the message the atlas as a JPEG of --texture-quality; --texture false (the
//   default, as reconstruct.texture) streams vertex colour only (no bake, no JPEG). A
//   heartbeat thread keeps stamping while frames make progress, and stops once one frame takes
//   longer than --stall-ms, so the supervisor sees a wedged device as a hang.
// - --capture-ring FRAMES --rig RIG: the same Pipeline on live frame sets, the newest one in the
//   frame ring of a capture worker (server/ipc/frame_set_message.h) each time it is ready for one;
//   the sets it had no time for are skipped and counted in its reader record (slot 0). RIG is the
//   capture rig (its calibration; the source: maps are the capture worker's business).
// With --standby-fd it prepares (loads and encodes, or warms up the Pipeline) and then waits to be
// activated by the supervisor, so a restart costs no process start-up.
// A restarted worker resumes at the frame after the newest one in the ring, so frame ids keep
// increasing. It stamps the ring's producer heartbeat at least every --heartbeat-ms.
// SIGINT/SIGTERM: exit 0.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <optional>
#include <thread>

#include "atlas/atlas_kernels.h"
#include "capture/sequence.h"
#include "capture/source/capture_rig.h"
#include "core/config.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "server/pipeline.h"
#include "solver/solver_kernels.h"
#include "server/cli/command.h"
#include "server/gateway/atlas_jpeg.h"
#include "server/gateway/stream_server.h"
#include "server/ipc/frame_set_message.h"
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
    auto* sequence =
        subcommand_->add_option("--sequence", sequence_, "Reconstruct this recorded sequence live with the Pipeline")
            ->excludes("--meshes");
    auto* capture_ring = subcommand_->add_option("--capture-ring", capture_ring_,
                                                 "Reconstruct the newest frame set of this frame ring (a capture worker's)")
                             ->excludes("--meshes")
                             ->excludes(sequence);
    subcommand_->add_option("--rig", rig_, "With --capture-ring: the capture rig (its calibration)")->needs(capture_ring);
    subcommand_->add_option("--pipeline-config", pipeline_config_,
                            "With --sequence: reconstruct config (configs/pipeline/reconstruct.yaml)");
    subcommand_->add_option("--texture", texture_,
                            "With --sequence/--capture-ring: bake the atlas and stream it as a JPEG "
                            "(false: vertex colour only)")
        ->capture_default_str();
    subcommand_->add_option("--texture-quality", texture_quality_, "JPEG quality of the streamed atlas")
        ->check(CLI::Range(1, 100))
        ->capture_default_str();
    subcommand_->add_option("--max-triangles", max_triangles_,
                            "With --sequence/--capture-ring: simplify each mesh to this many triangles "
                            "(0: the pipeline config's output.max_triangles)")
        ->check(CLI::Range(0, 100000000))
        ->capture_default_str();
    subcommand_->add_option("--stall-ms", stall_ms_,
                            "With --sequence: stop heartbeats when one frame takes longer than this")
        ->check(CLI::Range(1, 3600000))
        ->capture_default_str();
    subcommand_->add_option("--standby-fd", standby_fd_,
                            "Start as a standby: load and encode (or warm up the Pipeline), then wait for one byte "
                            "on this fd before attaching to the ring");
  }

  Status Run(const GlobalOptions& global) override {
    HOLOCAP_RETURN_IF_ERROR(WatchSupervisor());
    g_stop = 0;
    std::signal(SIGINT, OnWorkerStopSignal);
    std::signal(SIGTERM, OnWorkerStopSignal);
    if (!sequence_.empty() || !capture_ring_.empty()) return RunPipeline(global);
    HOLOCAP_ASSIGN_OR_RETURN(const MeshPlaylist list,
                             LoadMeshPlaylist(meshes_, DracoOptions{.position_bits = position_bits_}));
    const double fps = fps_ > 0 ? fps_ : list.fps;
    const bool loop = loop_ || list.sample;
    if (!WaitForActivation(standby_fd_, &g_stop)) return OkStatus();

    HOLOCAP_ASSIGN_OR_RETURN(uint64_t frame_id, ResumeFrameId());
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
  // The frame after the newest one in the ring (a restart keeps the ids increasing), or 0.
  Result<uint64_t> ResumeFrameId() const {
    Result<ipc::ShmRingReader> peek = ipc::ShmRingReader::Attach(ring_, -1);
    if (!peek.ok()) return peek.status().WithContext("reconstruct-worker --ring");
    std::string payload;
    if (peek->ReadLatest(&payload))
      if (Result<ipc::MeshMessage> m = ipc::DecodeMeshMessage(payload); m.ok()) return m->frame_id + 1;
    return uint64_t{0};
  }

  Status RunPipeline(const GlobalOptions& global) {
    const bool live = !capture_ring_.empty();
    std::unique_ptr<capture::SequenceReader> reader;
    calib::Rig rig;
    int64_t count = 0;
    if (live) {
      if (rig_.empty()) return InvalidArgumentError("--capture-ring needs --rig (the capture rig)");
      Result<capture::CaptureRig> crig = capture::LoadCaptureRig(rig_);
      if (!crig.ok()) return crig.status().WithContext("reconstruct-worker --rig");
      rig = crig->rig;
    } else {
      HOLOCAP_ASSIGN_OR_RETURN(reader, capture::SequenceReader::Open(sequence_));
      count = static_cast<int64_t>(reader->rows().size());
      if (count == 0) return InvalidArgumentError(fmt::format("--sequence {}: the sequence has no frames", sequence_));
      rig = reader->rig();
    }
    Result<Config> config =
        pipeline_config_.empty() ? Config::Parse("{}", "(defaults)") : Config::Load(pipeline_config_);
    if (!config.ok()) return config.status().WithContext("--pipeline-config");
    // --texture decides, whatever the pipeline config's output.texture says.
    HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(texture_ ? "output.texture=true" : "output.texture=false"));
    if (max_triangles_ > 0)
      HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(fmt::format("output.max_triangles={}", max_triangles_)));
    HOLOCAP_ASSIGN_OR_RETURN(ReconstructOptions options, ParseReconstructOptions(config->root()));
    HOLOCAP_ASSIGN_OR_RETURN(cl::Context ctx, cl::Context::Create({.device_index = global.device}));
    HOLOCAP_ASSIGN_OR_RETURN(auto registry, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                               fusion::EmbeddedKernels(),
                                                                               solver::EmbeddedKernels(),
                                                                               atlas::EmbeddedKernels()}));
    HOLOCAP_RETURN_IF_ERROR(registry->WarmUp());
    HOLOCAP_ASSIGN_OR_RETURN(auto pipeline, Pipeline::CreateReconstruct(*registry, rig, options));
    const double fps = fps_ > 0 ? fps_ : (reader && reader->info().fps > 0 ? reader->info().fps : 30.0);
    const DracoOptions draco{.position_bits = position_bits_};
    if (!WaitForActivation(standby_fd_, &g_stop)) return OkStatus();

    HOLOCAP_ASSIGN_OR_RETURN(uint64_t frame_id, ResumeFrameId());
    Result<ipc::ShmRingProducer> attached = ipc::ShmRingProducer::Attach(ring_);  // ready: first heartbeat
    if (!attached.ok()) return attached.status().WithContext("reconstruct-worker --ring");
    ipc::ShmRingProducer producer = std::move(attached).value();
    std::optional<ipc::ShmRingReader> frames;
    if (live) {
      Result<ipc::ShmRingReader> r = ipc::ShmRingReader::Attach(capture_ring_, 0);
      if (!r.ok()) return r.status().WithContext("reconstruct-worker --capture-ring");
      frames = std::move(r).value();
    }
    spdlog::info("reconstruct-worker: Pipeline on '{}' ({} frames, {} sensors, {}) into ring {} (generation {}), "
                 "from frame {}",
                 live ? "frame ring " + capture_ring_ : reader->info().name, live ? std::string("live")
                                                                                  : std::to_string(count),
                 rig.sensors.size(), ctx.info().name, ring_, producer.generation(), frame_id);

    // Heartbeats while frames make progress; a frame stuck past --stall-ms silences them.
    std::atomic<uint64_t> progress_ns{ipc::MonotonicNowNs()};
    std::atomic<bool> done{false};
    std::thread beater([&] {
      while (!done.load()) {
        if (ipc::MonotonicNowNs() - progress_ns.load() < static_cast<uint64_t>(stall_ms_) * 1'000'000ull)
          producer.Heartbeat();
        std::this_thread::sleep_for(std::chrono::milliseconds(heartbeat_ms_));
      }
    });
    const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
        std::chrono::duration<double>(1.0 / fps));
    auto next = std::chrono::steady_clock::now();
    uint64_t written = 0, skipped = 0;
    Status result = OkStatus();
    ipc::MeshMessage message;
    std::string payload;
    uint64_t bad_sets = 0, oversized = 0;
    while (!g_stop) {
      int64_t f = 0;  // the sequence frame, or the capture frame id
      double t = 0;
      Result<capture::FrameSet> set = capture::FrameSet{};
      if (live) {
        // The newest frame set (older ones are skipped and counted in the reader record).
        if (!frames->ReadLatest(&payload)) {
          frames->WaitForNewer(std::chrono::milliseconds(heartbeat_ms_));
          frames->Heartbeat();
          progress_ns = ipc::MonotonicNowNs();
          continue;
        }
        Result<ipc::FrameSetMessage> m = ipc::DecodeFrameSetMessage(payload);
        if (!m.ok()) {
          if (++bad_sets <= 5) spdlog::warn("reconstruct-worker: {}: {} (skipped)", capture_ring_, m.status().ToString());
          continue;
        }
        f = static_cast<int64_t>(m->frame_id);
        t = m->set.rig_time_ns * 1e-9;
        set = std::move(m->set);
      } else {
        if (!loop_ && frame_id >= static_cast<uint64_t>(count)) {
          std::this_thread::sleep_for(std::chrono::milliseconds(heartbeat_ms_));
          progress_ns = ipc::MonotonicNowNs();
          continue;
        }
        f = static_cast<int64_t>(frame_id % static_cast<uint64_t>(count));
        t = reader->rows()[f].time_ns * 1e-9;
        set = reader->ReadFrameSet(f);
      }
      TriangleMesh mesh;
      Result<FrameReport> r = set.ok() ? pipeline->ProcessFrame(*set, t, &mesh) : Result<FrameReport>(set.status());
      progress_ns = ipc::MonotonicNowNs();
      if (!r.ok() && r.status().code() != StatusCode::kInvalidArgument && r.status().code() != StatusCode::kDataLoss &&
          r.status().code() != StatusCode::kNotFound) {
        result = r.status().WithContext(fmt::format("{} frame {}", live ? "--capture-ring" : "--sequence", f));  // a device error: restart us
        break;
      }
      if (r.ok() && !mesh.vertices.empty()) {
        // The mesh is ready now: its capture_time_ns (docs/stream-protocol.md) is taken before the
        // Draco and JPEG encodes, so a client's latency figure includes them.
        const uint64_t ready_ns = RealtimeNowNs();
        Result<DracoMesh> drc = EncodeDracoMesh(mesh, draco);
        if (!drc.ok()) {
          result = drc.status().WithContext(fmt::format("{} frame {}", live ? "--capture-ring" : "--sequence", f));
          break;
        }
        message.frame_id = frame_id;
        message.capture_time_ns = ready_ns;
        message.mesh = std::move(drc).value();
        message.texture.clear();
        if (texture_ && mesh.textured()) {
          Result<std::string> jpeg = EncodeAtlasJpeg(mesh.texture, texture_quality_);
          if (!jpeg.ok()) {
            result = jpeg.status().WithContext(fmt::format("{} frame {}", live ? "--capture-ring" : "--sequence", f));
            break;
          }
          message.texture = std::move(jpeg).value();
        }
        std::string encoded = ipc::EncodeMeshMessage(message);
        if (!message.texture.empty() && encoded.size() > producer.ring().slot_bytes() && !mesh.colors.empty()) {
          // Too big for a ring slot with the atlas: this frame goes out in vertex colour instead.
          if (++oversized <= 5)
            spdlog::warn("reconstruct-worker: frame {}: the textured mesh is {} bytes ({} .drc + {} JPEG), over the "
                         "ring's slot_bytes {}: sent with vertex colour; raise ring.slot_bytes or lower "
                         "output.max_triangles",
                         f, encoded.size(), message.mesh.bytes.size(), message.texture.size(),
                         producer.ring().slot_bytes());
          DracoOptions plain = draco;
          plain.uvs = false;
          Result<DracoMesh> vertex_colour = EncodeDracoMesh(mesh, plain);
          if (!vertex_colour.ok()) {
            result = vertex_colour.status().WithContext(fmt::format("{} frame {}", live ? "--capture-ring" : "--sequence", f));
            break;
          }
          message.mesh = std::move(vertex_colour).value();
          message.texture.clear();
          encoded = ipc::EncodeMeshMessage(message);
        }
        result = producer.Write(encoded);
        if (!result.ok()) break;
        ++written;
      } else {
        ++skipped;  // a damaged frame or no surface: reported, no mesh
        spdlog::warn("reconstruct-worker: frame {}: no mesh ({})", f, r.ok() ? "no surface" : r.status().ToString());
      }
      ++frame_id;
      if (live) continue;  // paced by the capture: the next set when it is there
      next += period;
      const auto now = std::chrono::steady_clock::now();
      if (now < next) std::this_thread::sleep_for(next - now);
      else next = now;  // slower than --fps: run as fast as the Pipeline allows
    }
    done = true;
    beater.join();
    std::printf("holocap reconstruct-worker: stopped; %llu meshes written, %llu frames without a mesh, next frame "
                "%llu%s\n",
                static_cast<unsigned long long>(written), static_cast<unsigned long long>(skipped),
                static_cast<unsigned long long>(frame_id),
                frames ? fmt::format("; frame ring: {} read, {} skipped", frames->reads(), frames->skipped()).c_str()
                       : "");
    std::fflush(stdout);
    return result;
  }

  std::string sequence_, pipeline_config_;
  std::string capture_ring_, rig_;
  int stall_ms_ = 30000;
  bool texture_ = false;
  int texture_quality_ = 85;
  int max_triangles_ = 0;
  int standby_fd_ = -1;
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
