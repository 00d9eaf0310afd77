// `holocap reconstruct --sequence SEQ --out OUT [--format ply|obj|glb] [--texture on|off]
// [--max-triangles N] [--frames A:B] [--config FILE] [--set KEY=VALUE] [--correspondences none|prediction]`: non-rigid reconstruction of a recorded
// (or simulated) multi-view sequence, one mesh per frame (server/pipeline.h's frame flow).
//
// glb: Draco-compressed, with the per-triangle atlas as baseColor (atlas/glb_writer.h); obj: OBJ + MTL +
// PNG (atlas/obj_writer.h); ply: binary PLY with vertex colour. OUT/mesh/NNNNNN.<ext>, OUT/manifest.json and OUT/report.json (docs/formats.md). Each frame's mesh
// is written first (atomically), then the manifest and the report are rewritten atomically, so an
// interrupted run (Ctrl-C, a crash, a full disk) leaves a valid output of the frames done so far.
// Frames that cannot be read (a missing sensor folder, a corrupt PNG) or carry no depth at all are
// reported as skipped and the run goes on.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "atlas/atlas_kernels.h"
#include "atlas/glb_writer.h"
#include "atlas/obj_writer.h"
#include "capture/sequence.h"
#include "core/config.h"
#include "core/file_io.h"
#include "core/mesh_manifest.h"
#include "core/ply_io.h"
#include "core/progress.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "server/cli/command.h"
#include "server/pipeline.h"
#include "solver/solver_kernels.h"

namespace holocap::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

volatile std::sig_atomic_t g_interrupted = 0;
void OnInterrupt(int) { g_interrupted = 1; }

// Peak resident set size of this process (VmHWM), MiB; 0 when /proc is unavailable.
double PeakRssMb() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmHWM:", 0) == 0) {
      std::istringstream s(line.substr(6));
      double kb = 0;
      s >> kb;
      return kb / 1024.0;
    }
  }
  return 0;
}


Status ParseFrames(const std::string& spec, int64_t count, int64_t* a, int64_t* b) {
  *a = 0;
  *b = count;
  if (spec.empty()) return OkStatus();
  const size_t colon = spec.find(':');
  auto bad = [&] {
    return InvalidArgumentError(fmt::format(
        "--frames {}: expected A:B (frames A … B−1; either side may be empty, e.g. 10: or :60)", spec));
  };
  if (colon == std::string::npos) return bad();
  try {
    const std::string sa = spec.substr(0, colon), sb = spec.substr(colon + 1);
    size_t used = 0;
    if (!sa.empty()) {
      *a = std::stoll(sa, &used);
      if (used != sa.size()) return bad();
    }
    if (!sb.empty()) {
      *b = std::stoll(sb, &used);
      if (used != sb.size()) return bad();
    }
  } catch (const std::exception&) {
    return bad();
  }
  if (*a < 0 || *b <= *a || *a >= count)
    return InvalidArgumentError(
        fmt::format("--frames {}: the sequence has frames 0 … {}; choose 0 <= A < B", spec, count - 1));
  *b = std::min(*b, count);
  return OkStatus();
}

json FrameJson(const FrameReport& r) {
  json j = {{"frame", r.frame},
            {"timestamp_s", r.timestamp_s},
            {"tracking", std::string(TrackingStateName(r.tracking))},
            {"ms", r.stage_ms},
            {"alignment_error", r.alignment_error},
            {"mean_residual", r.mean_residual},
            {"observed_vertices", r.observed_vertices},
            {"key_vertices", r.key_vertices},
            {"nodes", r.nodes}};
  if (!r.key_event.empty()) j["key_event"] = r.key_event;
  if (!r.message.empty()) j["message"] = r.message;
  const solver::MatchingReport& m = r.matching;
  if (m.iterations > 0) {
    j["solver"] = {{"iterations", m.iterations},
                   {"converged", m.converged},
                   {"energy_initial", m.forward.initial.total},
                   {"energy_forward", m.forward.final.total},
                   {"energy_final", m.final.final.total},
                   {"rigid_rms_mm", 1e3 * m.rigid.rms_m},
                   {"pairs_source", m.source_pairs},
                   {"pairs_forward", m.forward_pairs},
                   {"pairs_backward", m.backward_pairs},
                   {"data_points", m.data_points},
                   {"data_fit", m.data_fit}};
    if (m.recovery_tried)
      j["solver"]["recovery"] = {{"kept", m.recovered}, {"pairs_first", m.recovery_pairs_first}, {"fit", m.recovery_fit}, {"ms", m.recovery_ms}};
    double backward_ms = 0;
    for (const solver::SolveReport& b : m.backward) backward_ms += b.ms;
    j["solver"]["ms"] = {{"total", m.ms}, {"forward", m.forward.ms}, {"backward", backward_ms}, {"final", m.final.ms}};
  }
  j["volume"] = {{"key_bricks", r.warp.key_bricks},
                 {"data_bricks_warped", r.warp.data_bricks},
                 {"data_bricks_dropped", r.warp.data_dropped},
                 {"warped_cubes", r.warp.warped_cubes},
                 {"bricks_in_use", r.integrate.bricks_in_use},
                 {"bricks_dropped", r.integrate.dropped_bricks}};
  if (r.refine.vertices > 0)
    j["refine"] = {{"vertices", r.refine.vertices},
                   {"targets", r.refine.targets},
                   {"mean_offset_mm", 1e3 * r.refine.mean_offset_m},
                   {"max_offset_mm", 1e3 * r.refine.max_offset_m},
                   {"ms", r.refine.ms}};
  if (r.detail.rays > 0)
    j["detail"] = {{"rays", r.detail.rays},
                   {"rays_dropped", r.detail.rays_dropped},
                   {"resampled_rays", r.detail.resampled_rays},
                   {"moved_vertices", r.detail.moved_vertices},
                   {"mean_offset_mm", 1e3 * r.detail.mean_offset_m},
                   {"max_offset_mm", 1e3 * r.detail.max_offset_m},
                   {"update_ms", r.detail.update_ms},
                   {"apply_ms", r.detail.apply_ms}};
  return j;
}

class ReconstructCommand final : public Command {
 public:
  explicit ReconstructCommand(CLI::App& app)
      : Command(app.add_subcommand("reconstruct", "Non-rigid reconstruction of a multi-view sequence: one mesh per "
                                                  "frame, with manifest.json and report.json")) {
    subcommand_->add_option("--sequence", sequence_, "Sequence folder (holocap sequence format)")->required();
    subcommand_->add_option("--out", out_, "Output folder (created; existing meshes are overwritten)")->required();
    subcommand_->add_option("--format", format_, "Mesh file format")
        ->capture_default_str()
        ->check(CLI::IsMember({"ply", "obj", "glb"}));
    subcommand_->add_option("--frames", frames_, "Frames A:B (A … B−1) of the sequence");
    subcommand_->add_option("--config", config_, "Reconstruct config YAML (configs/pipeline/reconstruct.yaml)");
    subcommand_->add_option("--set", overrides_, "Override a config key, e.g. --set fusion.voxel_m=0.006");
    subcommand_->add_option("--correspondences", correspondences_, "Correspondence source: none, prediction or learned");
    subcommand_->add_option("--texture", texture_,
                            "Per-triangle texture atlas for glb and obj (on by default; ply keeps vertex colour)")
        ->check(CLI::IsMember({"on", "off"}));
    subcommand_->add_option("--max-triangles", max_triangles_,
                            "Simplify each output mesh to at most this many triangles (0: keep all)");
    subcommand_->add_option("--detail", detail_,
                            "The 2.5D detail layer on the output mesh (config detail.enabled; default off)")
        ->check(CLI::IsMember({"on", "off"}));
  }

  Status Run(const GlobalOptions& global) override {
    HOLOCAP_ASSIGN_OR_RETURN(auto reader, capture::SequenceReader::Open(sequence_));
    const calib::Rig& rig = reader->rig();
    Result<Config> config = config_.empty() ? Config::Parse("{}", "(defaults)") : Config::Load(config_);
    HOLOCAP_RETURN_IF_ERROR(config.status());
    // The atlas is baked for glb and obj unless --texture off or the config's output.texture says
    // otherwise; --set still wins over both.
    bool config_texture = true;
    if (config->root().Has("output")) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode output, config->root().Child("output"));
      HOLOCAP_ASSIGN_OR_RETURN(config_texture, output.GetOr<bool>("texture", true));
    }
    const bool texture = format_ != "ply" && texture_ == "on" && config_texture;
    HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(fmt::format("output.texture={}", texture ? "true" : "false")));
    if (max_triangles_ >= 0)
      HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(fmt::format("output.max_triangles={}", max_triangles_)));
    if (!correspondences_.empty()) overrides_.push_back("tracking.correspondences=" + correspondences_);
    if (!detail_.empty()) overrides_.insert(overrides_.begin(), std::string("detail.enabled=") + (detail_ == "on" ? "true" : "false"));
    for (const std::string& o : overrides_) HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(o));
    HOLOCAP_ASSIGN_OR_RETURN(ReconstructOptions options, ParseReconstructOptions(config->root()));
    const int64_t count = static_cast<int64_t>(reader->rows().size());
    if (count == 0) return InvalidArgumentError(fmt::format("{}: the sequence has no frames", sequence_));
    int64_t first = 0, end = 0;
    HOLOCAP_RETURN_IF_ERROR(ParseFrames(frames_, count, &first, &end));

    const fs::path out(out_);
    std::error_code ec;
    fs::create_directories(out / "mesh", ec);
    if (ec) return DataLossError(fmt::format("{}: cannot create the output folder: {}", out_, ec.message()));

    HOLOCAP_ASSIGN_OR_RETURN(cl::Context ctx, cl::Context::Create({.device_index = global.device}));
    HOLOCAP_ASSIGN_OR_RETURN(auto registry, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                               fusion::EmbeddedKernels(),
                                                                               solver::EmbeddedKernels(),
                                                                               atlas::EmbeddedKernels()}));
    HOLOCAP_RETURN_IF_ERROR(registry->WarmUp());
    spdlog::info("reconstruct: frames {} … {} of '{}' ({} sensors) on {}", first, end - 1, reader->info().name,
                 rig.sensors.size(), ctx.info().name);
    HOLOCAP_ASSIGN_OR_RETURN(auto pipeline, Pipeline::CreateReconstruct(*registry, rig, options));

    MeshManifest manifest;
    manifest.fps = reader->info().fps > 0 ? reader->info().fps : 30.0;
    json frames_json = json::array();
    int counts[4] = {0, 0, 0, 0};
    int skipped = 0, key_frames = 0;
    g_interrupted = 0;
    std::signal(SIGINT, OnInterrupt);
    std::signal(SIGTERM, OnInterrupt);
    Progress progress("reconstruct", end - first);
    Status result = OkStatus();
    int64_t done = 0;
    for (int64_t f = first; f < end && !g_interrupted; ++f) {
      const double t = reader->rows()[f].time_ns * 1e-9;
      Result<capture::FrameSet> set = reader->ReadFrameSet(f);
      TriangleMesh mesh;
      Result<FrameReport> r = set.ok() ? pipeline->ProcessFrame(*set, t, &mesh) : Result<FrameReport>(set.status());
      if (!r.ok() && (r.status().code() == StatusCode::kInvalidArgument || r.status().code() == StatusCode::kDataLoss ||
                      r.status().code() == StatusCode::kNotFound)) {
        // A damaged or empty frame is reported and skipped; the run goes on.
        spdlog::error("frame {}: skipped: {}", f, r.status().ToString());
        frames_json.push_back({{"frame", f}, {"timestamp_s", t}, {"skipped", true}, {"message", r.status().ToString()}});
        ++skipped;
      } else if (!r.ok()) {
        result = r.status().WithContext(fmt::format("frame {}", f));
        break;
      } else if (mesh.vertices.empty()) {
        // No surface (e.g. lost with nothing to re-initialise from): reported, no mesh file.
        frames_json.push_back(FrameJson(*r));
        ++counts[static_cast<int>(r->tracking)];
        spdlog::warn("frame {}: no mesh: {}", f, r->message);
      } else {
        const std::string file = fmt::format("mesh/{:06d}.{}", f, format_);
        const std::string path = (out / file).string();
        Status w = format_ == "obj"   ? atlas::WriteTexturedObj(mesh, path)
                   : format_ == "glb" ? atlas::WriteDracoGlb(mesh, path, {})
                                      : WritePly(mesh, path);
        if (!w.ok()) {
          result = w.WithContext(fmt::format("frame {}: writing {}", f, path));
          break;
        }
        manifest.frames.push_back({f, file});
        json j = FrameJson(*r);
        j["file"] = file;
        j["mesh"] = {{"vertices", mesh.num_vertices()}, {"triangles", mesh.num_triangles()}};
        frames_json.push_back(std::move(j));
        ++counts[static_cast<int>(r->tracking)];
        if (!r->key_event.empty()) ++key_frames;
        if (r->tracking == TrackingState::kLost) spdlog::warn("frame {}: tracking lost: {}", f, r->message);
      }
      ++done;
      // Both files are rewritten atomically after every frame: what is on disk is always valid.
      Status m = WriteMeshManifest(manifest, (out / "manifest.json").string());
      json report = {{"format", "holocap-reconstruct-report"},
                     {"version", 1},
                     {"sequence", fs::absolute(sequence_).string()},
                     {"device", ctx.info().name},
                     {"voxel_m", options.volume.voxel_m},
                     {"frames_processed", done},
                     {"frames_ok", counts[0]},
                     {"frames_degraded", counts[1]},
                     {"frames_lost", counts[2]},
                     {"frames_reinit", counts[3]},
                     {"frames_skipped", skipped},
                     {"key_frames", key_frames},
                     {"peak_rss_mb", PeakRssMb()},
                     {"frames", frames_json}};
      if (m.ok()) m = WriteFileAtomically((out / "report.json").string(), report.dump(1));
      if (!m.ok()) {
        result = m.WithContext(fmt::format("frame {}: writing manifest.json / report.json in {}", f, out_));
        break;
      }
      progress.Update(done, fmt::format("{} ok, {} degraded, {} lost", counts[0], counts[1], counts[2]));
    }
    progress.Finish();
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
    HOLOCAP_RETURN_IF_ERROR(result);
    std::printf("reconstruct: %lld frames: %d OK, %d DEGRADED, %d LOST, %d REINIT, %d skipped; %d key frames; "
                "peak RSS %.0f MB\n",
                static_cast<long long>(done), counts[0], counts[1], counts[2], counts[3], skipped, key_frames,
                PeakRssMb());
    std::printf("reconstruct: wrote %s/{manifest.json,report.json,mesh/}\n", out_.c_str());
    std::fflush(stdout);
    if (g_interrupted)
      return UnavailableError(fmt::format("interrupted after {} frames; {} holds a valid output of those frames", done,
                                          out_));
    if (manifest.frames.empty()) return UnavailableError("no frame could be reconstructed; see report.json");
    return OkStatus();
  }

 private:
  std::string sequence_, out_, format_ = "ply", frames_, config_, correspondences_, texture_ = "on", detail_;
  int64_t max_triangles_ = -1;
  std::vector<std::string> overrides_;
};

}  // namespace

std::unique_ptr<Command> AddReconstructCommand(CLI::App& app) { return std::make_unique<ReconstructCommand>(app); }

}  // namespace holocap::server
