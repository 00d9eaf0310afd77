// `holocap calibrate intrinsics --board SPEC [--out cam.yaml] [--json] IMAGES...`: one camera's
// intrinsics from views of a chessboard or ChArUco target (calib/intrinsics_calibration.h), written
// as an OpenCV FileStorage cam.yaml; `holocap calibrate stereo --board SPEC --left L... --right R...
// [--out stereo.yaml] [--json]`: each camera's intrinsics, then the pair's extrinsics
// (calib/stereo_calibration.h); `holocap calibrate rig --sequence SEQ --board SPEC --out rig.yaml
// [--anchor ID] [--depth-scale] [--json]`: every bar's pose from a take of the target moved through
// the stage (calib/rig_calibration.h), and a per-bar depth scale from the board plane. Rejected
// views are logged with their reason; docs/formats.md describes the files and the JSON.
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
#include "calib/calibration_export.h"
#include "calib/intrinsics_calibration.h"
#include "calib/rig_calibration.h"
#include "calib/rig_io.h"
#include "calib/stereo_calibration.h"
#include "capture/sequence.h"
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

Image<uint8_t> ToGray(const ColorImage& c) {
  Image<uint8_t> g(c.width(), c.height());
  for (size_t i = 0; i < c.size(); ++i) {
    const Rgb8 p = c.data()[i];
    g.data()[i] = static_cast<uint8_t>((299 * p.r + 587 * p.g + 114 * p.b + 500) / 1000);
  }
  return g;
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

    rig_ = subcommand_->add_subcommand("rig", "Every bar's pose (and depth scale) from a take of the target moved "
                                              "through the stage");
    rig_->add_option("--sequence", sequence_, "The calibration take (a v1 sequence with colour; rig.yaml gives the "
                                              "intrinsics and color_T_depth)")
        ->required();
    rig_->add_option("--board", board_, board_help)->required()->check(board_check);
    rig_->add_option("--out", out_, "Write the calibrated rig.yaml here")->required();
    rig_->add_option("--anchor", anchor_, "Sensor id that keeps its pose and so defines the world (default: the first)");
    rig_->add_option("--world-board-frame", rig_options_.world_from_board_frame,
                     "Define the world by the board of this frame (row of frames.csv) lying face up on the floor, "
                     "instead of by the anchor's pose")
        ->check(CLI::NonNegativeNumber);
    rig_->add_flag("--depth-scale", apply_depth_scale_,
                   "Also correct each bar's depth unit by the scale measured on the board plane");
    rig_->add_flag("--depth-to-color", fit_depth_to_color_,
                   "Also fit each bar's color_T_depth to the board plane seen in its depth images (for sensors "
                   "without a factory depth-to-colour calibration; by default rig.yaml's is kept)");
    rig_->add_option("--min-views", rig_options_.min_views_per_sensor, "Fewest frames in which each bar sees the board")
        ->capture_default_str()
        ->check(CLI::Range(1, 100000));
    rig_->add_flag("--json", json_, "Print one JSON object (docs/formats.md) on stdout");

    export_ = subcommand_->add_subcommand("export", "Write a rig.yaml's cameras as a Kalibr camchain or OpenCV YAML");
    export_->add_option("--rig", rig_path_, "The rig.yaml to export")->required();
    export_->add_option("--format", format_, "kalibr (every sensor) or opencv (one sensor, --sensor)")
        ->required()
        ->check(CLI::IsMember({"kalibr", "opencv"}));
    export_->add_option("--camera", camera_, "Which camera of each sensor: color or depth")
        ->capture_default_str()
        ->check(CLI::IsMember({"color", "depth"}));
    export_->add_option("--sensor", sensor_, "Sensor id (--format opencv; default the first)");
    export_->add_option("--out", out_, "Output file")->required();

    import_ = subcommand_->add_subcommand("import", "Make a rig.yaml from a Kalibr camchain or an OpenCV YAML");
    import_->add_option("--format", format_, "kalibr (a camchain.yaml, cam0 is the world) or opencv (one camera)")
        ->required()
        ->check(CLI::IsMember({"kalibr", "opencv"}));
    import_->add_option("--in", in_, "The camchain.yaml or OpenCV FileStorage YAML")->required();
    import_->add_option("--sensor", sensor_, "Sensor id (--format opencv; default cam0)");
    import_->add_option("--translation-unit", translation_unit_m_,
                        "Metres per unit of T in an OpenCV file (0.001 when it is in mm)")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
    import_->add_option("--depth-unit", depth_unit_m_, "Depth unit of the sensors, metres per count")
        ->capture_default_str()
        ->check(CLI::PositiveNumber);
    import_->add_option("--out", out_, "Write the rig.yaml here")->required();
  }

  Status Run(const GlobalOptions&) override {
    if (export_->parsed()) return RunExport();
    if (import_->parsed()) return RunImport();
    Result<calib::BoardSpec> board = calib::ParseBoardSpec(board_);
    if (!board.ok()) return board.status().WithContext("--board");
    if (intrinsics_->parsed()) return RunIntrinsics(*board);
    if (rig_->parsed()) return RunRig(*board);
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

  Status RunRig(const calib::BoardSpec& board) {
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::SequenceReader> reader, capture::SequenceReader::Open(sequence_));
    const calib::Rig& rig = reader->rig();
    const int n_sensors = static_cast<int>(rig.sensors.size());
    calib::RigCalibrationOptions options = rig_options_;
    if (!anchor_.empty()) {
      options.anchor_sensor = rig.IndexOf(anchor_);
      if (options.anchor_sensor < 0)
        return InvalidArgumentError(fmt::format("--anchor {}: no such sensor in {}/rig.yaml", anchor_, sequence_));
    }
    // Pass 1: the board in every colour image.
    std::vector<std::vector<calib::BoardDetection>> detections;
    int no_color = 0;
    for (const capture::FrameRow& row : reader->rows()) {
      Result<capture::FrameSet> set = reader->ReadFrameSet(row.frame);
      if (!set.ok()) return set.status().WithContext(fmt::format("frame {}", row.frame));
      std::vector<calib::BoardDetection> per_sensor(n_sensors);
      for (int s = 0; s < n_sensors; ++s) {
        per_sensor[s].reason = "frame dropped";
        const capture::Frame* frame = set->ForSensor(s);
        if (frame == nullptr) continue;
        if (frame->color.empty()) {
          per_sensor[s].reason = "no colour image";
          ++no_color;
          continue;
        }
        HOLOCAP_ASSIGN_OR_RETURN(per_sensor[s], calib::DetectBoard(board, ToGray(frame->color)));
      }
      detections.push_back(std::move(per_sensor));
    }
    if (detections.empty()) return InvalidArgumentError(fmt::format("--sequence {}: the take has no frames", sequence_));
    if (no_color == static_cast<int>(detections.size()) * n_sensors)
      return InvalidArgumentError(fmt::format("--sequence {}: no colour images; calibrate rig detects the board in colour",
                                              sequence_));
    Result<calib::RigCalibration> calibrated = calib::CalibrateRigExtrinsics(board, rig, detections, options);
    if (!calibrated.ok()) return calibrated.status().WithContext(fmt::format("--sequence {}", sequence_));
    calib::RigCalibration& c = *calibrated;

    // fn(frame row, sensor, depth) for every depth image whose colour image showed the board.
    auto for_each_board_depth = [&](auto fn) -> Status {
      for (size_t i = 0; i < reader->rows().size(); ++i) {
        if (!c.board_seen[i]) continue;
        Result<capture::FrameSet> set = reader->ReadFrameSet(reader->rows()[i].frame);
        if (!set.ok()) return set.status().WithContext(fmt::format("frame {}", reader->rows()[i].frame));
        for (int s = 0; s < n_sensors; ++s) {
          const capture::Frame* frame = set->ForSensor(s);
          if (frame == nullptr || !detections[i][s].found || frame->depth.counts.empty()) continue;
          fn(i, s, frame->depth);
        }
      }
      return OkStatus();
    };

    // Optional pass: color_T_depth per bar from the board plane in its depth images (two rounds:
    // the pixels on the board are chosen through the current estimate).
    std::vector<json> depth_to_color(n_sensors);
    if (fit_depth_to_color_) {
      std::vector<std::vector<std::pair<size_t, DepthImage>>> depths(n_sensors);
      HOLOCAP_RETURN_IF_ERROR(for_each_board_depth(
          [&](size_t i, int s, const DepthImage& depth) { depths[s].emplace_back(i, depth); }));
      for (int s = 0; s < n_sensors; ++s) {
        calib::Sensor& sensor = c.rig.sensors[s];
        const Transform world_T_color = sensor.world_T_color();
        Result<calib::DepthToColorFit> fit = InvalidArgumentError("no depth images");
        for (int round = 0; round < 2; ++round) {
          std::vector<calib::BoardPlaneObservation> obs;
          for (const auto& [i, depth] : depths[s]) {
            const Transform color_T_board = world_T_color.inverse() * c.world_T_board[i];
            calib::BoardPlaneObservation o;
            calib::CollectBoardPlanePoints(board, sensor.depth, sensor.color_T_depth.inverse() * color_T_board,
                                           color_T_board, depth.counts, depth.unit_m, &o);
            obs.push_back(std::move(o));
          }
          fit = calib::FitDepthToColor(obs, sensor.color_T_depth);
          if (!fit.ok()) break;
          sensor.color_T_depth = fit->color_T_depth;
          sensor.world_T_depth = world_T_color * sensor.color_T_depth;
        }
        if (!fit.ok())
          return fit.status().WithContext(fmt::format("--depth-to-color: sensor '{}'", sensor.id));
        const Eigen::Vector3d t = fit->color_T_depth.translation();
        depth_to_color[s] = {{"T", {t.x(), t.y(), t.z()}},
                             {"planes", fit->planes},
                             {"points", fit->points},
                             {"rms_m", fit->rms_m},
                             {"depth_scale", fit->depth_scale},
                             {"normal_spread", fit->weakest_normal_spread}};
        if (!json_)
          spdlog::info("calibrate rig: {}: color_T_depth from {} board planes ({} pixels, rms {:.1f} mm): T ({:.2f}, "
                       "{:.2f}, {:.2f}) mm",
                       sensor.id, fit->planes, fit->points, 1e3 * fit->rms_m, 1e3 * t.x(), 1e3 * t.y(), 1e3 * t.z());
      }
    }

    // Pass 2: the board plane in every depth image where the colour camera saw the board.
    std::vector<calib::DepthPlaneSamples> samples(n_sensors);
    HOLOCAP_RETURN_IF_ERROR(for_each_board_depth([&](size_t i, int s, const DepthImage& depth) {
      const calib::Sensor& sensor = c.rig.sensors[s];
      calib::CollectDepthPlaneSamples(board, sensor.depth, sensor.world_T_depth.inverse() * c.world_T_board[i],
                                      depth.counts, depth.unit_m, &samples[s]);
    }));
    json sensors = json::array();
    for (int s = 0; s < n_sensors; ++s) {
      calib::Sensor& sensor = c.rig.sensors[s];
      const Eigen::Vector3d t = sensor.world_T_depth.translation();
      json j = {{"id", sensor.id},
                {"views", c.sensors[s].views},
                {"rms_px", c.sensors[s].rms_px},
                {"position_m", {t.x(), t.y(), t.z()}}};
      if (fit_depth_to_color_) j["depth_to_color"] = depth_to_color[s];
      Result<calib::DepthCorrection> depth = calib::FitDepthCorrection(samples[s], /*fit_offset=*/false);
      if (depth.ok()) {
        Result<calib::DepthCorrection> affine = calib::FitDepthCorrection(samples[s], /*fit_offset=*/true);
        j["depth_scale"] = depth->scale;
        j["depth_samples"] = depth->samples;
        j["depth_rms_m"] = depth->rms_m;
        if (affine.ok()) {
          j["depth_affine_scale"] = affine->scale;
          j["depth_affine_offset_m"] = affine->offset_m;
        }
        if (apply_depth_scale_) sensor.depth_unit_m /= depth->scale;
        if (!json_)
          spdlog::info("calibrate rig: {}: {} views, rms {:.3f} px, depth scale {:.5f} ({} pixels, rms {:.1f} mm){}",
                       sensor.id, c.sensors[s].views, c.sensors[s].rms_px, depth->scale, depth->samples,
                       1e3 * depth->rms_m, apply_depth_scale_ ? ", applied" : "");
      } else {
        j["depth_scale_error"] = depth.status().message();
        if (!json_)
          spdlog::info("calibrate rig: {}: {} views, rms {:.3f} px; no depth scale: {}", sensor.id, c.sensors[s].views,
                       c.sensors[s].rms_px, depth.status().message());
      }
      sensors.push_back(std::move(j));
    }
    if (Status s = calib::SaveRig(c.rig, out_); !s.ok()) return s.WithContext("--out");
    if (json_) {
      const json j = {{"format", "holocap-calibrate-rig"},
                      {"version", 1},
                      {"sequence", sequence_},
                      {"board", board.ToString()},
                      {"anchor", rig.sensors[options.anchor_sensor].id},
                      {"world_board_frame", options.world_from_board_frame},
                      {"rms_px", c.rms_px},
                      {"frames", detections.size()},
                      {"frames_used", c.frames_used},
                      {"views_used", c.observations},
                      {"views_dropped", c.views_dropped},
                      {"iterations", c.iterations},
                      {"depth_scale_applied", apply_depth_scale_},
                      {"sensors", sensors},
                      {"out", out_}};
      std::printf("%s\n", j.dump().c_str());
    } else {
      spdlog::info("calibrate rig: rms {:.3f} px over {} views in {} of {} frames; wrote {}", c.rms_px, c.observations,
                   c.frames_used, detections.size(), out_);
    }
    return OkStatus();
  }

  Status RunExport() {
    HOLOCAP_ASSIGN_OR_RETURN(const calib::Rig rig, calib::LoadRig(rig_path_));
    const calib::ExportCamera camera = camera_ == "depth" ? calib::ExportCamera::kDepth : calib::ExportCamera::kColor;
    Result<std::string> text = format_ == "kalibr"
                                   ? calib::RigToKalibrCamchain(rig, camera)
                                   : calib::SensorToOpenCvYaml(rig, sensor_.empty() ? rig.sensors.front().id : sensor_, camera);
    if (!text.ok()) return text.status().WithContext(rig_path_);
    if (Status s = WriteFileAtomically(out_, *text); !s.ok()) return s.WithContext("--out");
    spdlog::info("calibrate export: wrote {} ({} {})", out_, format_, camera_);
    return OkStatus();
  }

  // rig.yaml from the formats `export` writes: every camera is both the sensor's depth and colour
  // model (color_T_depth identity; edit it for a real depth/colour pair).
  Status RunImport() {
    Result<calib::Rig> rig =
        format_ == "kalibr"
            ? calib::ImportKalibrCamchain(in_, depth_unit_m_)
            : calib::ImportOpenCvCalibration(in_, {.sensor_id = sensor_.empty() ? "cam0" : sensor_,
                                                   .translation_unit_m = translation_unit_m_,
                                                   .depth_unit_m = depth_unit_m_});
    if (!rig.ok()) return rig.status().WithContext("--in");
    if (Status s = calib::SaveRig(*rig, out_); !s.ok()) return s.WithContext("--out");
    spdlog::info("calibrate import: wrote {} ({} sensor(s) from {} {})", out_, rig->sensors.size(), format_, in_);
    return OkStatus();
  }

  CLI::App* export_ = nullptr;
  CLI::App* import_ = nullptr;
  std::string in_;
  double translation_unit_m_ = 1.0, depth_unit_m_ = 0.001;
  std::string rig_path_, format_, camera_ = "color", sensor_;
  CLI::App* intrinsics_ = nullptr;
  CLI::App* rig_ = nullptr;
  std::string sequence_, anchor_;
  bool apply_depth_scale_ = false;
  bool fit_depth_to_color_ = false;
  calib::RigCalibrationOptions rig_options_;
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
