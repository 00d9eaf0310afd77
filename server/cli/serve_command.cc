// `holocap serve [--meshes DIR] [--port P] [--token T] [--fps F] [--loop]`: streams a folder of
// meshes (`holocap reconstruct`'s OUT/manifest.json, docs/formats.md) to WebSocket clients at
// the given fps, and serves the browser viewer (web/), GET /status and GET /metrics
// (server/gateway/stream_server.h, docs/stream-protocol.md). Without --meshes it streams a small
// built-in animated sample. Each mesh is Draco-encoded once at start (with --encode-live, as it is
// published instead, and start-up only reads them). SIGINT and SIGTERM close
// every client with 1001 and exit 0. With --config FILE it runs the multi-process server instead
// (`holocap supervise`, server/process/supervisor.h), --port and --token overriding the config.
// --texture-sample streams the built-in sample textured: corner UVs into a per-triangle atlas of
// its vertex colours, sent as a JPEG beside the .drc (docs/stream-protocol.md "Texture"), so
// clients can exercise the texture path without the Pipeline (which bakes real atlases).
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <thread>
#include <vector>

#include "server/cli/command.h"
#include "server/gateway/atlas_jpeg.h"
#include "server/gateway/draco_mesh_codec.h"
#include "server/gateway/stream_server.h"
#include "server/gateway/web_root.h"
#include "server/process/mesh_playlist.h"

namespace holocap::server {
namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void OnStopSignal(int) { g_stop = 1; }

std::string RandomToken() {
  std::random_device rd;
  std::string t;
  for (int i = 0; i < 4; ++i) t += fmt::format("{:08x}", rd());
  return t;
}

// Gives `mesh` corner UVs into a per-triangle atlas of its vertex colours: triangle f gets a
// kCell × kCell texel square (row-major), its corners at texel centres 1 and kCell - 2 of the
// square's left, top and bottom; each texel is the barycentric blend of the vertex colours at its
// centre, clamped to the triangle, so the square's rim repeats the triangle's edge (no bleeding).
void AtlasFromVertexColours(TriangleMesh* mesh) {
  constexpr int kCell = 8;
  const int faces = static_cast<int>(mesh->triangles.size());
  const int cols = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(faces))));
  const int rows = (faces + cols - 1) / cols;
  mesh->texture = ColorImage(cols * kCell, rows * kCell);
  mesh->corner_uvs.resize(3 * static_cast<size_t>(faces));
  const float w = static_cast<float>(mesh->texture.width()), h = static_cast<float>(mesh->texture.height());
  constexpr float kLeg = kCell - 3;  // texel centres 1 … kCell - 2
  for (int f = 0; f < faces; ++f) {
    const int ox = (f % cols) * kCell, oy = (f / cols) * kCell;
    const Eigen::Vector2f a(ox + 1.5f, oy + 1.5f);
    mesh->corner_uvs[3 * f] = {a.x() / w, a.y() / h};
    mesh->corner_uvs[3 * f + 1] = {(a.x() + kLeg) / w, a.y() / h};
    mesh->corner_uvs[3 * f + 2] = {a.x() / w, (a.y() + kLeg) / h};
    const Eigen::Vector3i& t = mesh->triangles[f];
    for (int y = 0; y < kCell; ++y)
      for (int x = 0; x < kCell; ++x) {
        const float u = std::max(0.0f, (x + 0.5f - 1.5f) / kLeg), v = std::max(0.0f, (y + 0.5f - 1.5f) / kLeg);
        const float sum = std::max(1.0f, u + v);
        const float wb = u / sum, wc = v / sum, wa = 1 - wb - wc;
        const Rgb8 ca = mesh->colors[t[0]], cb = mesh->colors[t[1]], cc = mesh->colors[t[2]];
        auto mix = [&](uint8_t p, uint8_t q, uint8_t r) {
          return static_cast<uint8_t>(std::lround(std::clamp(wa * p + wb * q + wc * r, 0.0f, 255.0f)));
        };
        mesh->texture.at(ox + x, oy + y) = {mix(ca.r, cb.r, cc.r), mix(ca.g, cb.g, cc.g), mix(ca.b, cb.b, cc.b)};
      }
  }
}

class ServeCommand final : public Command {
 public:
  explicit ServeCommand(CLI::App& app)
      : Command(app.add_subcommand("serve", "Stream meshes to WebSocket clients and serve the browser viewer")) {
    subcommand_->add_option("--config", config_,
                            "Serve config (configs/serve/demo.yaml): run as supervised processes (reconstruct, "
                            "gateway) instead of in this one");
    subcommand_->add_option("--meshes", meshes_,
                            "Mesh folder with manifest.json (holocap reconstruct --out), or the manifest itself; "
                            "default: a built-in animated sample");
    subcommand_->add_option("--port", port_, "TCP port (0: any free port, printed)")->capture_default_str();
    subcommand_->add_option("--bind", bind_, "Address to listen on (0.0.0.0 exposes the stream to the network)")
        ->capture_default_str();
    subcommand_->add_option("--token", token_,
                            "Stream token clients send in their hello (env HOLOCAP_TOKEN; default: a random one, "
                            "printed in the viewer URL)");
    subcommand_->add_option("--fps", fps_, "Frames per second (default: the manifest's fps)")
        ->check(CLI::Range(0.001, 1000.0));
    subcommand_->add_flag("--loop", loop_, "Start again after the last mesh (the built-in sample always loops)");
    subcommand_->add_option("--web", web_, "Viewer folder to serve at / (default: web/ of the source tree)");
    subcommand_->add_option("--allow-origin", origins_,
                            "Allowed browser Origin, repeatable (default: http://127.0.0.1:PORT and "
                            "http://localhost:PORT)");
    subcommand_->add_option("--max-clients", max_clients_, "Most WebSocket clients at once")
        ->check(CLI::Range(1, 4096))
        ->capture_default_str();
    subcommand_->add_option("--position-bits", position_bits_, "Draco position quantisation bits")
        ->check(CLI::Range(8, 20))
        ->capture_default_str();
    subcommand_->add_flag("--texture-sample", texture_sample_,
                          "Stream the built-in sample with an atlas JPEG and corner UVs (a per-triangle atlas of "
                          "its vertex colours) instead of vertex colour");
    subcommand_->add_option("--texture-quality", texture_quality_, "JPEG quality of --texture-sample's atlas")
        ->check(CLI::Range(1, 100))
        ->capture_default_str();
    subcommand_->add_option("--draco-speed", draco_speed_,
                            "Draco encode/decode speed, 0 (smallest) … 10 (fastest, sequential: several times larger)")
        ->check(CLI::Range(0, 10))
        ->capture_default_str();
    subcommand_->add_flag("--encode-live", encode_live_,
                          "Draco-encode each mesh as it is published, stamping capture_time_ns before the encode as "
                          "the live reconstruct worker does (to measure mesh-ready → decoded latency), instead of "
                          "encoding every mesh once at start-up");
    subcommand_->add_option("--frames", max_frames_, "Exit after publishing this many meshes, or after the last one without --loop (0: never)")
        ->check(CLI::NonNegativeNumber);
  }

  Status Run(const GlobalOptions& global) override {
    if (!config_.empty()) {
      SupervisorOverrides o;
      if (subcommand_->count("--port")) o.port = port_;
      if (subcommand_->count("--token")) o.token = token_;
      return RunSupervisorFromFile(config_, o, global);
    }
    if (texture_sample_ && !meshes_.empty())
      return InvalidArgumentError("--texture-sample textures the built-in sample: leave out --meshes");
    if (texture_sample_ && encode_live_)
      return InvalidArgumentError("--encode-live encodes geometry only: leave out --texture-sample");
    const DracoOptions draco{.position_bits = position_bits_, .speed = draco_speed_};
    Result<MeshPlaylist> list = LoadMeshPlaylist(meshes_, draco, encode_live_);
    if (!list.ok()) return list.status();
    const size_t count = list->size();
    std::vector<DracoMesh> encoded = std::move(list->meshes);  // empty with --encode-live
    encode_seconds_ = std::move(list->encode_seconds);
    std::vector<std::string> textures(count);  // atlas JPEGs; empty: vertex colour
    if (texture_sample_) {
      for (size_t f = 0; f < count; ++f) {
        TriangleMesh mesh = SampleMesh(static_cast<int>(f), static_cast<int>(count));
        AtlasFromVertexColours(&mesh);
        HOLOCAP_ASSIGN_OR_RETURN(encoded[f], EncodeDracoMesh(mesh, draco));
        Result<std::string> jpeg = EncodeAtlasJpeg(mesh.texture, texture_quality_);
        if (!jpeg.ok()) return jpeg.status().WithContext("--texture-sample");
        textures[f] = std::move(jpeg).value();
      }
    }
    double fps = list->fps;
    if (fps_ > 0) fps = fps_;
    const bool loop = loop_ || meshes_.empty();

    StreamServerOptions options;
    options.bind_address = bind_;
    options.port = port_;
    bool printed_token = false;
    if (!token_.empty()) {
      options.token = token_;
    } else if (const char* env = std::getenv("HOLOCAP_TOKEN"); env != nullptr && env[0] != '\0') {
      options.token = env;
    } else {
      options.token = RandomToken();
      printed_token = true;
    }
    options.allowed_origins = origins_;
    options.web_root = FindWebRoot(web_);
    if (options.web_root.empty()) spdlog::warn("serve: no web/index.html found; the viewer is not served (pass --web DIR)");
    options.fps = fps;
    options.max_clients = max_clients_;
    Result<std::unique_ptr<StreamServer>> started = StreamServer::Start(options);
    if (!started.ok()) return started.status().WithContext("serve");
    std::unique_ptr<StreamServer> server = std::move(started).value();
    if (!encode_live_)  // with --encode-live the histogram holds the per-publish encodes only
      for (double seconds : encode_seconds_) server->RecordEncodeSeconds(seconds);  // measured at load

    const std::string host = bind_ == "0.0.0.0" ? "127.0.0.1" : bind_;
    std::printf("holocap serve: %zu meshes at %.3g fps%s; listening on http://%s:%u/\n", count, fps,
                loop ? " in a loop" : "", host.c_str(), server->port());
    std::printf("holocap serve: viewer http://%s:%u/%s  stream ws://%s:%u/stream  status /status  metrics /metrics\n",
                host.c_str(), server->port(), printed_token ? ("#token=" + options.token).c_str() : "", host.c_str(),
                server->port());
    std::fflush(stdout);

    g_stop = 0;
    std::signal(SIGINT, OnStopSignal);
    std::signal(SIGTERM, OnStopSignal);
    const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
        std::chrono::duration<double>(1.0 / fps));
    auto next = std::chrono::steady_clock::now();
    int64_t published = 0;
    size_t index = 0;
    bool done = false;
    while (!g_stop) {
      const auto now = std::chrono::steady_clock::now();
      if (done || now < next) {
        std::this_thread::sleep_for(std::min<std::chrono::steady_clock::duration>(
            done ? std::chrono::milliseconds(50) : next - now, std::chrono::milliseconds(50)));
        continue;
      }
      if (encode_live_) {
        const uint64_t ready_ns = RealtimeNowNs();
        const auto t0 = std::chrono::steady_clock::now();
        Result<DracoMesh> drc = EncodeDracoMesh(list->sources[index], draco);
        if (!drc.ok()) return drc.status().WithContext(fmt::format("--encode-live: mesh {}", index));
        server->RecordEncodeSeconds(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        server->Publish(*drc, textures[index], ready_ns, static_cast<uint64_t>(published));
      } else {
        server->Publish(encoded[index], textures[index], RealtimeNowNs(), static_cast<uint64_t>(published));
      }
      ++published;
      next += period;
      if (now - next > 10 * period) next = now + period;  // fell far behind (suspended): do not burst
      if (max_frames_ > 0 && published >= max_frames_) break;
      if (++index == count) {
        index = 0;
        if (!loop) {
          if (max_frames_ > 0) break;  // --frames without --loop: stop after the last mesh
          done = true;
          std::printf("holocap serve: all %zu meshes sent; serving until SIGINT/SIGTERM\n", count);
          std::fflush(stdout);
        }
      }
    }
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
    const StreamServerStats stats = server->stats();
    server->Stop();
    std::printf("holocap serve: stopped; %llu meshes published, %llu messages sent, %llu dropped (latest-only), "
                "%llu connections rejected\n",
                static_cast<unsigned long long>(stats.frames_in), static_cast<unsigned long long>(stats.frames_out),
                static_cast<unsigned long long>(stats.frames_dropped), static_cast<unsigned long long>(stats.rejected));
    std::fflush(stdout);
    return OkStatus();
  }

 private:
  std::string config_;
  std::string meshes_;
  uint16_t port_ = 8080;
  std::string bind_ = "127.0.0.1";
  std::string token_;
  double fps_ = 0;
  bool loop_ = false;
  std::string web_;
  std::vector<std::string> origins_;
  int max_clients_ = 32;
  int position_bits_ = 12;
  int draco_speed_ = DracoOptions{}.speed;
  bool encode_live_ = false;
  int64_t max_frames_ = 0;
  bool texture_sample_ = false;
  int texture_quality_ = 85;
  std::vector<double> encode_seconds_;
};

}  // namespace

std::unique_ptr<Command> AddServeCommand(CLI::App& app) { return std::make_unique<ServeCommand>(app); }

}  // namespace holocap::server
