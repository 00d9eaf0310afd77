// `holocap calibrate intrinsics --board SPEC [--out cam.yaml] [--json] IMAGES...`: one camera's
// intrinsics from views of a chessboard or ChArUco target (calib/intrinsics_calibration.h), written
// as an OpenCV FileStorage cam.yaml; `holocap calibrate stereo --board SPEC --left L... --right R...
// [--out stereo.yaml] [--json]`: each camera's intrinsics, then the pair's extrinsics
// (calib/stereo_calibration.h). Rejected views are logged with their reason; docs/formats.md
// describes the files and the JSON.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "calib/board_detection.h"
#include "calib/board_spec.h"
#include "calib/intrinsics_calibration.h"
#include "calib/stereo_calibration.h"
#include "core/file_io.h"
#include "server/cli/command.h"

namespace holocap::server {
namespace {

using nlohmann::json;

// A directory stands for the images in it (sorted by name).
Result<std::vector<std::string>> ExpandImages(const std::vector<std::string>& args, const std::string& option) {
  std::vector<std::string> files;
  for (const std::string& a : args) {
    std::error_code ec;
    if (std::filesystem::is_directory(a, ec)) {
      std::vector<std::string> in_dir;
      for (const auto& e : std::filesystem::directory_iterator(a, ec)) {
        std::string ext = e.path().extension().string();
        std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
        if (e.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" ||
                                    ext == ".tiff" || ext == ".bmp" || ext == ".pgm" || ext == ".ppm"))
          in_dir.push_back(e.path().string());
      }
      if (in_dir.empty()) return NotFoundError(fmt::format("{} {}: the directory holds no images (png, jpg, tif, bmp, pgm)", option, a));
      std::sort(in_dir.begin(), in_dir.end());
      files.insert(files.end(), in_dir.begin(), in_dir.end());
    } else {
      files.push_back(a);
    }
  }
  if (files.empty()) return InvalidArgumentError(fmt::format("{}: no images given", option));
  return files;
}

Result<std::vector<calib::BoardView>> DetectAll(const calib::BoardSpec& board, const std::vector<std::string>& files) {
  std::vector<calib::BoardView> views;
  for (const std::string& f : files) {
    Result<calib::BoardDetection> d = calib::DetectBoardInFile(board, f);
    if (!d.ok()) return d.status();
    spdlog::debug("calibrate: {}: {}", f, d->found ? fmt::format("{} corners", d->ids.size()) : d->reason);
    views.push_back({std::filesystem::path(f).filename().string(), std::move(*d)});
  }
  return views;
}

json IntrinsicsJson(const calib::IntrinsicsCalibration& c, const calib::BoardSpec& board) {
  json views = json::array();
  for (const calib::ViewResult& v : c.views) {
    json j = {{"name", v.name}, {"used", v.used}, {"corners", v.corners}};
    if (v.used) {
      j["rms_px"] = v.rms_px;
      j["max_residual_px"] = v.max_residual_px;
      const Eigen::Vector3d t = v.camera_T_board.translation();
      j["distance_m"] = t.norm();
    } else {
      j["reason"] = v.reason;
    }
    views.push_back(std::move(j));
  }
  return {{"board", board.ToString()},
          {"image_width", c.camera.width},
          {"image_height", c.camera.height},
          {"rms_px", c.rms_px},
          {"fx", c.camera.fx},
          {"fy", c.camera.fy},
          {"cx", c.camera.cx},
          {"cy", c.camera.cy},
          {"dist", c.camera.distortion.k},
          {"std", {{"fx", c.fx_std_px}, {"fy", c.fy_std_px}, {"cx", c.cx_std_px}, {"cy", c.cy_std_px}, {"dist", c.dist_std}}},
          {"views_used", c.views_used},
          {"views_rejected", c.views_rejected},
          {"tilt_spread_deg", c.tilt_spread_deg},
          {"coverage", {{"cols", c.coverage.cols},
                        {"rows", c.coverage.rows},
                        {"counts", c.coverage.counts},
                        {"cells_fraction", c.coverage.cells_fraction},
                        {"border_fraction", c.coverage.border_fraction},
                        {"empty_regions", c.coverage.empty_regions}}},
          {"views", views}};
}

void LogIntrinsics(const std::string& label, const calib::IntrinsicsCalibration& c) {
  for (const calib::ViewResult& v : c.views)
    if (!v.used) spdlog::warn("calibrate {}: {} rejected: {}", label, v.name, v.reason);
  spdlog::info("calibrate {}: rms {:.3f} px over {} views ({} rejected); fx {:.2f} fy {:.2f} cx {:.2f} cy {:.2f}; "
               "dist [{:.5f}, {:.5f}, {:.5f}, {:.5f}, {:.5f}]",
               label, c.rms_px, c.views_used, c.views_rejected, c.camera.fx, c.camera.fy, c.camera.cx, c.camera.cy,
               c.camera.distortion.k[0], c.camera.distortion.k[1], c.camera.distortion.k[2], c.camera.distortion.k[3],
               c.camera.distortion.k[4]);
  spdlog::info("calibrate {}: coverage {:.0f} % of the image grid, {:.0f} % of its border; board tilts span {:.1f} deg",
               label, 100 * c.coverage.cells_fraction, 100 * c.coverage.border_fraction, c.tilt_spread_deg);
  if (!c.coverage.empty_regions.empty())
    spdlog::warn("calibrate {}: no corners in the {} of the image; add views with the board there", label,
                 fmt::join(c.coverage.empty_regions, ", "));
}

class CalibrateCommand final : public Command {
 public:
  explicit CalibrateCommand(CLI::App& app)
      : Command(app.add_subcommand("calibrate", "Calibrate cameras from views of a chessboard or ChArUco target")) {
    subcommand_->require_subcommand(1);
    const std::string board_help =
        "Target: chessboard:COLSxROWS:SQUARE_M (inner corners) or charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT (squares)";
    // A malformed --board is a usage error (exit 2).
    const CLI::Validator board_check(
        [](std::string& v) -> std::string {
          Result<calib::BoardSpec> b = calib::ParseBoardSpec(v);
          return b.ok() ? "" : b.status().message();
        },
        "SPEC");
    intrinsics_ = subcommand_->add_subcommand("intrinsics", "One camera's intrinsics (pinhole + k1 k2 p1 p2 k3)");
    intrinsics_->add_option("--board", board_, board_help)->required()->check(board_check);
    intrinsics_->add_option("--out", out_, "Write the calibration here (OpenCV FileStorage YAML, e.g. cam.yaml)");
    intrinsics_->add_flag("--json", json_, "Print one JSON object (docs/formats.md) on stdout");
    AddSolveOptions(intrinsics_);
    intrinsics_->add_option("images", images_, "Images of the target, or directories of them")->required();

    stereo_ = subcommand_->add_subcommand("stereo", "A camera pair: both cameras' intrinsics, then the extrinsics");
    stereo_->add_option("--board", board_, board_help)->required()->check(board_check);
    stereo_->add_option("--left", left_, "Left images (or a directory), in capture order")->required();
    stereo_->add_option("--right", right_, "Right images (or a directory), the same instants as --left")->required();
    stereo_->add_option("--out", out_, "Write the pair here (OpenCV FileStorage YAML: M1 D1 M2 D2 R T)");
    stereo_->add_flag("--json", json_, "Print one JSON object (docs/formats.md) on stdout");
    AddSolveOptions(stereo_);
  }

  Status Run(const GlobalOptions&) override {
    Result<calib::BoardSpec> board = calib::ParseBoardSpec(board_);
    if (!board.ok()) return board.status().WithContext("--board");
    if (intrinsics_->parsed()) return RunIntrinsics(*board);
    return RunStereo(*board);
  }

 private:
  void AddSolveOptions(CLI::App* app) {
    app->add_flag("--fix-aspect-ratio", options_.fix_aspect_ratio, "Solve one focal length (fx = fy)");
    app->add_flag("--zero-tangent", options_.zero_tangent, "No tangential distortion (p1 = p2 = 0)");
    app->add_flag("--fix-k3", options_.fix_k3, "No k3 (narrow lenses, few views)");
    app->add_option("--min-views", options_.min_views, "Fewest views with the board")
        ->capture_default_str()
        ->check(CLI::Range(3, 100000));
  }

  Status RunIntrinsics(const calib::BoardSpec& board) {
    HOLOCAP_ASSIGN_OR_RETURN(const std::vector<std::string> files, ExpandImages(images_, "IMAGES"));
    HOLOCAP_ASSIGN_OR_RETURN(const std::vector<calib::BoardView> views, DetectAll(board, files));
    HOLOCAP_ASSIGN_OR_RETURN(const calib::IntrinsicsCalibration c, calib::CalibrateIntrinsics(board, views, options_));
    if (!out_.empty()) {
      if (Status s = calib::SaveOpenCvIntrinsics(c, board, out_); !s.ok()) return s.WithContext("--out");
    }
    if (json_) {
      json j = {{"format", "holocap-calibrate-intrinsics"}, {"version", 1}};
      j.update(IntrinsicsJson(c, board));
      if (!out_.empty()) j["out"] = out_;
      std::printf("%s\n", j.dump().c_str());
    } else {
      LogIntrinsics("intrinsics", c);
      if (!out_.empty()) spdlog::info("calibrate intrinsics: wrote {}", out_);
    }
    return OkStatus();
  }

  Status RunStereo(const calib::BoardSpec& board) {
    HOLOCAP_ASSIGN_OR_RETURN(const std::vector<std::string> left_files, ExpandImages(left_, "--left"));
    HOLOCAP_ASSIGN_OR_RETURN(const std::vector<std::string> right_files, ExpandImages(right_, "--right"));
    if (left_files.size() != right_files.size())
      return InvalidArgumentError(fmt::format("--left has {} images and --right {}; give one right image per left image",
                                              left_files.size(), right_files.size()));
    HOLOCAP_ASSIGN_OR_RETURN(const std::vector<calib::BoardView> left, DetectAll(board, left_files));
    HOLOCAP_ASSIGN_OR_RETURN(const std::vector<calib::BoardView> right, DetectAll(board, right_files));
    Result<calib::IntrinsicsCalibration> l = calib::CalibrateIntrinsics(board, left, options_);
    if (!l.ok()) return l.status().WithContext("--left");
    Result<calib::IntrinsicsCalibration> r = calib::CalibrateIntrinsics(board, right, options_);
    if (!r.ok()) return r.status().WithContext("--right");
    HOLOCAP_ASSIGN_OR_RETURN(const calib::StereoCalibration s,
                             calib::CalibrateStereo(board, left, right, l->camera, r->camera));
    if (!out_.empty()) {
      if (Status st = WriteFileAtomically(out_, calib::StereoToOpenCvYaml(s)); !st.ok()) return st.WithContext("--out");
    }
    const Eigen::Vector3d t = s.right_T_left.translation();
    const Eigen::AngleAxisd rotation(s.right_T_left.linear());
    if (json_) {
      json rejected = s.rejected;
      json j = {{"format", "holocap-calibrate-stereo"},
                {"version", 1},
                {"board", board.ToString()},
                {"baseline_m", s.baseline_m},
                {"rms_px", s.rms_px},
                {"T", {t.x(), t.y(), t.z()}},
                {"rotation_deg", rotation.angle() * 180 / 3.14159265358979323846},
                {"R", {s.right_T_left.linear().row(0)[0], s.right_T_left.linear().row(0)[1], s.right_T_left.linear().row(0)[2],
                       s.right_T_left.linear().row(1)[0], s.right_T_left.linear().row(1)[1], s.right_T_left.linear().row(1)[2],
                       s.right_T_left.linear().row(2)[0], s.right_T_left.linear().row(2)[1], s.right_T_left.linear().row(2)[2]}},
                {"pairs_used", s.pairs_used},
                {"pairs_rejected", rejected},
                {"left", IntrinsicsJson(*l, board)},
                {"right", IntrinsicsJson(*r, board)}};
      if (!out_.empty()) j["out"] = out_;
      std::printf("%s\n", j.dump().c_str());
    } else {
      LogIntrinsics("stereo left", *l);
      LogIntrinsics("stereo right", *r);
      for (const std::string& m : s.rejected) spdlog::warn("calibrate stereo: pair {} rejected", m);
      spdlog::info("calibrate stereo: baseline {:.2f} mm, T ({:.2f}, {:.2f}, {:.2f}) mm, rotation {:.3f} deg, rms {:.3f} "
                   "px over {} pairs",
                   1e3 * s.baseline_m, 1e3 * t.x(), 1e3 * t.y(), 1e3 * t.z(), rotation.angle() * 180 / 3.14159265358979323846,
                   s.rms_px, s.pairs_used);
      if (!out_.empty()) spdlog::info("calibrate stereo: wrote {}", out_);
    }
    return OkStatus();
  }

  CLI::App* intrinsics_ = nullptr;
  CLI::App* stereo_ = nullptr;
  std::string board_;
  std::string out_;
  bool json_ = false;
  calib::IntrinsicsOptions options_;
  std::vector<std::string> images_, left_, right_;
};

}  // namespace

std::unique_ptr<Command> AddCalibrateCommand(CLI::App& app) { return std::make_unique<CalibrateCommand>(app); }

}  // namespace holocap::server
