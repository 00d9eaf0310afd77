// `holocap sequence check SEQ [--json] [--deep]`,
// `holocap sequence import --from tum|7scenes DIR --out SEQ [--name N] [--frames N]` and
// `holocap sequence rebuild-index SEQ [--dry-run]` (capture/record/sequence_index.h).
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cstdio>

#include "capture/import/seven_scenes_importer.h"
#include "capture/import/tum_importer.h"
#include "capture/record/sequence_index.h"
#include "capture/sequence.h"
#include "server/cli/command.h"

namespace holocap::server {
namespace {

class SequenceCommand final : public Command {
 public:
  explicit SequenceCommand(CLI::App& app)
      : Command(app.add_subcommand("sequence", "Check or import holocap sequences (format v1)")) {
    subcommand_->require_subcommand(1);
    check_ = subcommand_->add_subcommand(
        "check", "Validate a sequence and print a summary; exits 1 when it is invalid");
    check_->add_option("SEQ", check_dir_, "Sequence folder")->required();
    check_->add_flag("--json", json_, "Print the summary as JSON on stdout");
    check_->add_flag("--deep", deep_, "Decode every image and mesh (default: presence, and the first frame's images)");

    import_ = subcommand_->add_subcommand("import", "Import a public RGB-D dataset as a holocap sequence");
    import_->add_option("--from", from_, "Dataset layout")->required()->check(CLI::IsMember({"tum", "7scenes"}));
    import_->add_option("DIR", in_dir_, "Dataset folder")->required();
    import_->add_option("--out", out_dir_, "Sequence folder to write (empty or absent)")->required();
    import_->add_option("--name", name_, "Sequence name (default: the dataset folder's name)");
    import_->add_option("--frames", max_frames_, "Import at most N frames")->check(CLI::PositiveNumber);
    import_->add_flag("--overwrite", overwrite_, "Allow writing into a non-empty --out folder");

    rebuild_ = subcommand_->add_subcommand(
        "rebuild-index", "Rebuild frames.csv and sequence.yaml from the files (after a recorder crash)");
    rebuild_->add_option("SEQ", check_dir_, "Sequence folder")->required();
    rebuild_->add_flag("--dry-run", dry_run_, "Report what would change, change nothing");
  }

  Status Run(const GlobalOptions&) override {
    if (check_->parsed()) return RunCheck();
    if (rebuild_->parsed()) return RunRebuild();
    return RunImport();
  }

 private:
  Status RunCheck() {
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::SequenceReader> reader, capture::SequenceReader::Open(check_dir_));
    const capture::SequenceReader::CheckReport report = reader->Check({.deep = deep_});
    const capture::SequenceInfo& info = reader->info();
    if (json_) {
      nlohmann::json sensors = nlohmann::json::array();
      for (const calib::Sensor& s : reader->rig().sensors)
        sensors.push_back({{"id", s.id},
                           {"depth_size", {s.depth.width, s.depth.height}},
                           {"color_size", {s.color.width, s.color.height}},
                           {"depth_unit_m", s.depth_unit_m}});
      nlohmann::json out = {{"valid", report.ok()},
                            {"name", info.name},
                            {"fps", info.fps},
                            {"frames", info.frame_count},
                            {"sensors", sensors},
                            {"dropped_cells", report.dropped_cells},
                            {"depth_images", report.depth_images},
                            {"color_images", report.color_images},
                            {"mask_images", report.mask_images},
                            {"missing_images", report.missing_images},
                            {"stray_images", report.stray_images},
                            {"decoded_images", report.decoded_images},
                            {"gt_meshes", report.gt_meshes},
                            {"gt_trajectory", report.gt_trajectory},
                            {"problems", report.problems}};
      std::printf("%s\n", out.dump(2).c_str());
    } else {
      std::printf("sequence %s: '%s', %.6g fps, %lld frames\n", check_dir_.c_str(), info.name.c_str(), info.fps,
                  static_cast<long long>(info.frame_count));
      for (const calib::Sensor& s : reader->rig().sensors)
        std::printf("  sensor %-12s depth %dx%d (unit %g m), color %dx%d\n", s.id.c_str(), s.depth.width,
                    s.depth.height, s.depth_unit_m, s.color.width, s.color.height);
      std::printf("  images: %lld depth, %lld color, %lld mask; %lld dropped cells; %lld missing; %lld stray\n",
                  static_cast<long long>(report.depth_images), static_cast<long long>(report.color_images),
                  static_cast<long long>(report.mask_images), static_cast<long long>(report.dropped_cells),
                  static_cast<long long>(report.missing_images), static_cast<long long>(report.stray_images));
      std::printf("  decoded %lld images (%s)\n", static_cast<long long>(report.decoded_images),
                  deep_ ? "--deep: all" : "first frame; --deep decodes all");
      std::printf("  ground truth: %lld meshes, trajectory %s\n", static_cast<long long>(report.gt_meshes),
                  report.gt_trajectory ? "yes" : "no");
      for (const std::string& p : report.problems) std::printf("  problem: %s\n", p.c_str());
      std::printf("%s\n", report.ok() ? "valid" : "INVALID");
    }
    if (!report.ok())
      return InvalidArgumentError(fmt::format("{}: invalid sequence ({} problem{}; first: {})", check_dir_,
                                              report.problems.size(), report.problems.size() == 1 ? "" : "s",
                                              report.problems.front()));
    return OkStatus();
  }

  Status RunImport() {
    const auto start = std::chrono::steady_clock::now();
    capture::ImportSummary summary;
    capture::ImportOptions base{.in_dir = in_dir_, .out_dir = out_dir_, .name = name_, .max_frames = max_frames_,
                                .overwrite = overwrite_};
    if (from_ == "tum") {
      capture::TumImportOptions options;
      static_cast<capture::ImportOptions&>(options) = base;
      HOLOCAP_ASSIGN_OR_RETURN(summary, capture::ImportTum(options));
    } else {
      HOLOCAP_ASSIGN_OR_RETURN(summary, capture::ImportSevenScenes(base));
    }
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("imported %lld of %lld frames from %s (%s) into %s in %.1f s\n",
                static_cast<long long>(summary.frames_written), static_cast<long long>(summary.source_frames),
                in_dir_.c_str(), from_.c_str(), out_dir_.c_str(), seconds);
    std::printf("  intrinsics: %s\n", summary.intrinsics_source.c_str());
    if (summary.skipped_unmatched)
      std::printf("  left out %lld depth images without a colour image within 20 ms\n",
                  static_cast<long long>(summary.skipped_unmatched));
    if (summary.skipped_no_pose)
      std::printf("  left out %lld frames without a ground-truth pose within 20 ms\n",
                  static_cast<long long>(summary.skipped_no_pose));
    if (summary.invalid_depth_pixels)
      std::printf("  set %lld invalid (65535) depth pixels to 0 (no data)\n",
                  static_cast<long long>(summary.invalid_depth_pixels));
    std::printf("  trajectory: %s\n", summary.trajectory ? "groundtruth/trajectory.txt" : "none");
    return OkStatus();
  }

  Status RunRebuild() {
    HOLOCAP_ASSIGN_OR_RETURN(capture::RebuildIndexReport r,
                             capture::RebuildSequenceIndex(check_dir_, {.dry_run = dry_run_}));
    for (const std::string& note : r.notes) std::printf("  %s\n", note.c_str());
    std::printf("%s %s: %lld rows kept (%lld dropped%s), %lld stray and %lld temporary files removed%s\n",
                dry_run_ ? "would rebuild" : "rebuilt", check_dir_.c_str(), static_cast<long long>(r.rows_kept),
                static_cast<long long>(r.rows_dropped), r.partial_row ? ", a partial row" : "",
                static_cast<long long>(r.stray_files_removed), static_cast<long long>(r.temp_files_removed),
                r.from_files ? " (from the depth files; stamps from fps)" : "");
    return OkStatus();
  }

  CLI::App* check_ = nullptr;
  CLI::App* import_ = nullptr;
  CLI::App* rebuild_ = nullptr;
  bool dry_run_ = false;
  std::string check_dir_;
  bool json_ = false;
  bool deep_ = false;
  std::string from_;
  std::string in_dir_;
  std::string out_dir_;
  std::string name_;
  int64_t max_frames_ = -1;
  bool overwrite_ = false;
};

}  // namespace

std::unique_ptr<Command> AddSequenceCommand(CLI::App& app) { return std::make_unique<SequenceCommand>(app); }

}  // namespace holocap::server
