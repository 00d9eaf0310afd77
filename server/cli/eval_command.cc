// `holocap eval --sequence SEQ --meshes OUT [--json FILE] [--samples N] [--trajectory FILE]`:
// scores a reconstruction output folder against a sequence's ground truth (docs/formats.md).
//   accuracy:     N points sampled uniformly on each output mesh → distance to the GT surface;
//   completeness: N points sampled on the GT surface → fraction within 5 mm and 10 mm of the output;
//   trajectory:   with --trajectory and SEQ/groundtruth/trajectory.txt, ATE RMSE and RPE.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>

#include "capture/sequence.h"
#include "core/mesh_manifest.h"
#include "core/ply_io.h"
#include "core/surface_metrics.h"
#include "core/trajectory.h"
#include "server/cli/command.h"
#include "core/file_io.h"

namespace holocap::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

json MetricsJson(const SurfaceMetrics& m) {
  return {{"accuracy_mm",
           {{"mean", m.accuracy_mean_mm},
            {"rms", m.accuracy_rms_mm},
            {"median", m.accuracy_median_mm},
            {"p95", m.accuracy_p95_mm},
            {"max", m.accuracy_max_mm},
            {"samples", m.accuracy_samples}}},
          {"completeness",
           {{"within_5mm", m.completeness_5mm},
            {"within_10mm", m.completeness_10mm},
            {"samples", m.completeness_samples}}}};
}

std::string TableRow(const std::string& label, const SurfaceMetrics& m) {
  return fmt::format("{:>8} {:>10.3f} {:>10.3f} {:>10.3f} {:>10.3f} {:>9.2f}% {:>9.2f}%\n", label,
                     m.accuracy_mean_mm, m.accuracy_rms_mm, m.accuracy_median_mm, m.accuracy_p95_mm,
                     100 * m.completeness_5mm, 100 * m.completeness_10mm);
}

Status WriteTextAtomically(const std::string& path, const std::string& text) {
  return WriteFileAtomically(path, text).WithContext("--json");
}

class EvalCommand final : public Command {
 public:
  explicit EvalCommand(CLI::App& app)
      : Command(app.add_subcommand("eval", "Score reconstructed meshes against a sequence's ground truth")) {
    subcommand_->add_option("--sequence", sequence_, "Sequence folder with groundtruth/mesh/NNNNNN.ply")
        ->required();
    // At least one of --meshes and --trajectory (CLI11 reports neither as a usage error, exit 2).
    CLI::Option_group* inputs = subcommand_->add_option_group("inputs", "What to evaluate (one or both)");
    inputs->add_option("--meshes", meshes_, "Reconstruction output folder holding manifest.json");
    inputs->add_option("--trajectory", trajectory_,
                       "Estimated sensor trajectory (TUM) to compare with groundtruth/trajectory.txt");
    inputs->require_option(1, 2);
    subcommand_->add_option("--json", json_path_, "Also write the results as JSON to this file");
    subcommand_->add_option("--samples", samples_, "Points sampled on each mesh per frame")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    subcommand_->add_option("--seed", seed_, "Sampling seed")->capture_default_str();
  }

  Status Run(const GlobalOptions& /*global*/) override {
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::SequenceReader> reader, capture::SequenceReader::Open(sequence_));
    json out = {{"format", "holocap-eval"}, {"version", 1}, {"sequence", sequence_}};
    std::string table;
    if (!meshes_.empty()) {
      const fs::path manifest_path = fs::path(meshes_) / "manifest.json";
      HOLOCAP_ASSIGN_OR_RETURN(MeshManifest manifest, ReadMeshManifest(manifest_path.string()));
      if (manifest.frames.empty())
        return InvalidArgumentError(fmt::format("{}: frames: the list is empty; nothing to evaluate", manifest_path.string()));
      std::set<int64_t> sequence_frames;
      for (const capture::FrameRow& row : reader->rows()) sequence_frames.insert(row.frame);

      json frames_json = json::array();
      SurfaceDistances pooled;
      table = fmt::format("{:>8} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}\n", "frame", "acc mean", "acc rms",
                                      "acc med", "acc p95", "<=5mm", "<=10mm");
      table += fmt::format("{:>8} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}\n", "", "mm", "mm", "mm", "mm", "compl",
                           "compl");
      for (size_t i = 0; i < manifest.frames.size(); ++i) {
        const MeshManifestFrame& entry = manifest.frames[i];
        if (!sequence_frames.contains(entry.frame))
          return InvalidArgumentError(fmt::format("{}: frames[{}].frame: {} is not a frame of {} (frames.csv has {} rows)",
                                                  manifest_path.string(), i, entry.frame, sequence_, reader->rows().size()));
        const fs::path mesh_path = fs::path(meshes_) / entry.file;
        Result<TriangleMesh> output = ReadPly(mesh_path.string());
        if (!output.ok())
          return output.status().WithContext(fmt::format("{}: frames[{}].file", manifest_path.string(), i));
        Result<TriangleMesh> gt = reader->ReadGroundTruthMesh(entry.frame);
        if (!gt.ok()) return gt.status().WithContext(fmt::format("ground truth of frame {}", entry.frame));
        Result<SurfaceDistances> d =
            ComputeSurfaceDistances(*output, *gt, {.num_samples = samples_, .seed = seed_ + 2 * static_cast<uint64_t>(i)});
        if (!d.ok())
          return d.status().WithContext(fmt::format("frame {} ({} vs groundtruth)", entry.frame, mesh_path.string()));
        const SurfaceMetrics m = SummarizeSurfaceDistances(*d);
        json fj = MetricsJson(m);
        fj["frame"] = entry.frame;
        fj["file"] = entry.file;
        frames_json.push_back(std::move(fj));
        table += TableRow(std::to_string(entry.frame), m);
        pooled.accuracy_m.insert(pooled.accuracy_m.end(), d->accuracy_m.begin(), d->accuracy_m.end());
        pooled.completeness_m.insert(pooled.completeness_m.end(), d->completeness_m.begin(), d->completeness_m.end());
        spdlog::debug("eval: frame {}: accuracy mean {:.3f} mm", entry.frame, m.accuracy_mean_mm);
      }
      const SurfaceMetrics overall = SummarizeSurfaceDistances(pooled);
      table += TableRow("overall", overall);

      out["meshes"] = meshes_;
      out["samples_per_mesh"] = samples_;
      out["seed"] = seed_;
      out["frames"] = frames_json;
      json overall_json = MetricsJson(overall);
      overall_json["frames"] = manifest.frames.size();
      out["overall"] = overall_json;
    }
    out["trajectory"] = nullptr;

    if (!trajectory_.empty()) {
      if (!reader->HasGroundTruthTrajectory())
        return NotFoundError(fmt::format("--trajectory given, but {} has no groundtruth/trajectory.txt (only rigid, "
                                         "moving-sensor takes have one)", sequence_));
      HOLOCAP_ASSIGN_OR_RETURN(std::vector<TimedPose> gt, reader->ReadGroundTruthTrajectory());
      HOLOCAP_ASSIGN_OR_RETURN(std::vector<TimedPose> est, ReadTumTrajectory(trajectory_));
      Result<AteResult> ate = ComputeAte(gt, est);
      if (!ate.ok()) return ate.status().WithContext(fmt::format("--trajectory {}", trajectory_));
      Result<RpeResult> rpe = ComputeRpe(gt, est);
      if (!rpe.ok()) return rpe.status().WithContext(fmt::format("--trajectory {}", trajectory_));
      out["trajectory"] = {{"file", trajectory_},
                           {"pairs", ate->num_pairs},
                           {"ate_m", {{"rmse", ate->rmse_m}, {"mean", ate->mean_m}, {"median", ate->median_m},
                                      {"max", ate->max_m}}},
                           {"rpe", {{"pairs", rpe->num_pairs},
                                    {"translation_rmse_m", rpe->translation_rmse_m},
                                    {"translation_mean_m", rpe->translation_mean_m},
                                    {"rotation_rmse_deg", rpe->rotation_rmse_deg},
                                    {"rotation_mean_deg", rpe->rotation_mean_deg}}}};
      table += fmt::format("\ntrajectory: {} associated poses; ATE RMSE {:.2f} mm; RPE {:.2f} mm, {:.3f} deg per frame "
                           "(RMSE)\n", ate->num_pairs, 1e3 * ate->rmse_m, 1e3 * rpe->translation_rmse_m,
                           rpe->rotation_rmse_deg);
    }

    std::fputs(table.c_str(), stdout);
    std::fflush(stdout);
    if (!json_path_.empty()) HOLOCAP_RETURN_IF_ERROR(WriteTextAtomically(json_path_, out.dump(2) + "\n"));
    return OkStatus();
  }

 private:
  std::string sequence_;
  std::string meshes_;
  std::string json_path_;
  std::string trajectory_;
  int samples_ = 20000;
  uint64_t seed_ = 1;
};

}  // namespace

std::unique_ptr<Command> AddEvalCommand(CLI::App& app) { return std::make_unique<EvalCommand>(app); }

}  // namespace holocap::server
