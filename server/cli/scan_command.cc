// `holocap scan --sequence SEQ --out DIR`: rigid scanning of a static scene with one moving sensor
// (KinectFusion / Kintinuous lineage). Writes DIR/mesh.ply, DIR/trajectory.txt (TUM) and
// DIR/report.json.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <filesystem>
#include <fstream>

#include "capture/sequence.h"
#include "core/config.h"
#include "core/file_io.h"
#include "core/ply_io.h"
#include "core/progress.h"
#include "core/trajectory.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "server/cli/command.h"
#include "server/pipeline.h"
#include "solver/solver_kernels.h"

namespace holocap::server {
namespace {

namespace fs = std::filesystem;

Status WriteJsonAtomically(const nlohmann::json& j, const fs::path& path) {
  return WriteFileAtomically(path.string(), j.dump(1) + "\n");
}

class ScanCommand final : public Command {
 public:
  explicit ScanCommand(CLI::App& app)
      : Command(app.add_subcommand("scan", "Rigid scan of a static scene from one moving sensor: mesh, trajectory, report")) {
    subcommand_->add_option("--sequence", sequence_, "Input sequence (docs/sequence-format.md)")->required();
    subcommand_->add_option("--out", out_, "Output folder: mesh.ply, trajectory.txt, report.json")->required();
    subcommand_->add_option("--sensor", sensor_, "Sensor id to scan with (default: the first)");
    subcommand_->add_option("--config", config_, "Scan config YAML (configs/pipeline/scan.yaml)");
    subcommand_->add_option("--set", overrides_, "Override a config key, e.g. --set fusion.voxel_m=0.01");
    subcommand_->add_option("--frames", max_frames_, "Process at most this many frames")->check(CLI::PositiveNumber);
  }

  Status Run(const GlobalOptions& global) override {
    HOLOCAP_ASSIGN_OR_RETURN(auto reader, capture::SequenceReader::Open(sequence_));
    const calib::Rig& rig = reader->rig();

    Result<Config> config = config_.empty() ? Config::Parse("{}", "(defaults)") : Config::Load(config_);
    HOLOCAP_RETURN_IF_ERROR(config.status());
    if (!sensor_.empty()) overrides_.push_back("sensor=" + sensor_);
    for (const std::string& o : overrides_) HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(o));
    HOLOCAP_ASSIGN_OR_RETURN(ScanOptions options, ParseScanOptions(config->root(), rig));
    spdlog::debug("scan config:\n{}", config->Dump());

    std::error_code ec;
    fs::create_directories(out_, ec);
    if (ec) return DataLossError(fmt::format("{}: cannot create the output folder: {}", out_, ec.message()));

    HOLOCAP_ASSIGN_OR_RETURN(cl::Context ctx, cl::Context::Create({.device_index = global.device}));
    HOLOCAP_ASSIGN_OR_RETURN(auto registry, cl::ProgramRegistry::Create(
                                                ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(),
                                                      solver::EmbeddedKernels()}));
    HOLOCAP_RETURN_IF_ERROR(registry->WarmUp());
    spdlog::info("scan: {} frames of '{}' with sensor '{}' on {}", reader->info().frame_count,
                 reader->info().name, rig.sensors[options.sensor_index].id, ctx.info().name);
    HOLOCAP_ASSIGN_OR_RETURN(auto pipeline, Pipeline::CreateScan(*registry, rig, options));

    int64_t frames = reader->info().frame_count;
    if (max_frames_ > 0) frames = std::min<int64_t>(frames, max_frames_);
    nlohmann::json frames_json = nlohmann::json::array();
    int tracked = 0, lost = 0, missing = 0;
    Progress progress("scan", frames);
    for (int64_t f = 0; f < frames; ++f) {
      const double t = reader->rows()[f].time_ns * 1e-9;
      Result<capture::FrameSet> set = reader->ReadFrameSet(f);
      ScanFrameReport r;
      if (!set.ok()) {
        // A damaged frame is reported and skipped; the scan goes on.
        spdlog::error("frame {}: {}", f, set.status().ToString());
        r.frame = f;
        r.timestamp_s = t;
        r.state = ScanFrameState::kMissing;
        r.message = set.status().ToString();
      } else {
        HOLOCAP_ASSIGN_OR_RETURN(r, pipeline->ProcessScanFrame(*set, t));
      }
      if (r.state == ScanFrameState::kTracked || r.state == ScanFrameState::kFirst) ++tracked;
      if (r.state == ScanFrameState::kLost) ++lost, spdlog::warn("frame {}: tracking lost: {}", f, r.message);
      if (r.state == ScanFrameState::kMissing) ++missing;
      frames_json.push_back(FrameJson(r));
      progress.Update(f + 1, fmt::format("{} tracked, {} lost", tracked, lost));
    }
    progress.Finish();

    HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh mesh, pipeline->ExtractScanMesh());
    const fs::path out(out_);
    HOLOCAP_RETURN_IF_ERROR(WritePly(mesh, (out / "mesh.ply").string()));
    HOLOCAP_RETURN_IF_ERROR(WriteTumTrajectory(pipeline->trajectory(), (out / "trajectory.txt").string()));
    HOLOCAP_ASSIGN_OR_RETURN(int bricks, pipeline->volume().NumBricks());
    HOLOCAP_ASSIGN_OR_RETURN(int64_t dropped, pipeline->volume().DroppedBricksTotal());
    nlohmann::json report = {
        {"format", "holocap-scan-report"}, {"version", 1}, {"sequence", fs::absolute(sequence_).string()},
        {"sensor", rig.sensors[options.sensor_index].id}, {"device", ctx.info().name},
        {"voxel_m", options.volume.voxel_m}, {"truncation_m", options.volume.truncation_m},
        {"frames_processed", frames}, {"frames_tracked", tracked}, {"frames_lost", lost},
        {"frames_missing", missing}, {"bricks", bricks}, {"bricks_dropped_total", dropped},
        {"host_bricks", pipeline->host_bricks()},
        {"mesh", {{"vertices", mesh.num_vertices()}, {"triangles", mesh.num_triangles()}}}, {"frames", frames_json}};
    HOLOCAP_RETURN_IF_ERROR(WriteJsonAtomically(report, out / "report.json"));
    std::printf("scan: %d of %lld frames tracked (%d lost, %d missing); mesh %zu vertices, %zu triangles\n", tracked,
                static_cast<long long>(frames), lost, missing, mesh.num_vertices(), mesh.num_triangles());
    std::printf("scan: wrote %s/{mesh.ply,trajectory.txt,report.json}\n", out_.c_str());
    if (tracked == 0) return UnavailableError("no frame could be tracked; see report.json for each frame's reason");
    return OkStatus();
  }

 private:
  static nlohmann::json FrameJson(const ScanFrameReport& r) {
    nlohmann::json j = {{"frame", r.frame},
                        {"timestamp_s", r.timestamp_s},
                        {"state", std::string(ScanFrameStateName(r.state))},
                        {"stage_ms", r.stage_ms}};
    if (!r.message.empty()) j["message"] = r.message;
    if (r.state == ScanFrameState::kTracked || r.state == ScanFrameState::kLost) {
      const solver::AlignRigidLevelReport& fine = r.align.levels[0];
      j["icp_rms_m"] = fine.icp_rms_m;
      j["icp_inliers"] = fine.icp_inliers;
      j["photometric_rms"] = fine.photometric_rms;
      j["eigenvalue_ratio"] = r.align.eigenvalue_ratio;
      nlohmann::json iters = nlohmann::json::array();
      for (const auto& l : r.align.levels) iters.push_back(l.iterations);
      j["iterations"] = iters;
    }
    if (r.integrated) {
      j["bricks_in_use"] = r.integrate.bricks_in_use;
      j["bricks_allocated"] = r.integrate.allocated_bricks;
      j["bricks_dropped"] = r.integrate.dropped_bricks;
      if (r.stream.ran) {
        j["streamed_out"] = r.stream.streamed_out;
        j["streamed_in"] = r.stream.streamed_in;
        j["host_bricks"] = r.stream.host_bricks;
      }
    }
    return j;
  }

  std::string sequence_, out_, sensor_, config_;
  std::vector<std::string> overrides_;
  int64_t max_frames_ = 0;
};

}  // namespace

std::unique_ptr<Command> AddScanCommand(CLI::App& app) { return std::make_unique<ScanCommand>(app); }

}  // namespace holocap::server
