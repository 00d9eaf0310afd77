// `holocap simulate [--rig RIG] [--subject SPEC] --frames N --out SEQ [...]`: renders a studio take
// with exact ground truth (capture/simulator/README.md) and writes it as a v1 sequence.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "calib/rig_io.h"
#include "capture/simulator/simulate_sequence.h"
#include "capture/simulator/studio8_rig.h"
#include "capture/simulator/studio_simulator.h"
#include "calib/board_spec.h"
#include "capture/simulator/board_subject.h"
#include "capture/simulator/subject.h"
#include "server/cli/command.h"

#ifndef HOLOCAP_SOURCE_DIR
#define HOLOCAP_SOURCE_DIR ""
#endif

namespace holocap::server {
namespace {

// A relative path that does not exist from the current directory is looked up in the source
// tree baked in at build time (so the defaults work from any directory).
std::filesystem::path ResolveInSource(const std::string& path) {
  const std::filesystem::path p(path);
  if (p.is_absolute() || std::filesystem::exists(p)) return p;
  const std::filesystem::path in_source = std::filesystem::path(HOLOCAP_SOURCE_DIR) / p;
  return std::filesystem::exists(in_source) ? in_source : p;
}

class SimulateCommand final : public Command {
 public:
  explicit SimulateCommand(CLI::App& app)
      : Command(app.add_subcommand("simulate", "Render a simulated studio take with ground truth as a v1 sequence")) {
    subcommand_->add_option("--rig", rig_, "rig.yaml of the studio")->capture_default_str();
    subcommand_->add_option("--subject", subject_,
                            "cesiumman | gltf:PATH[:ANIMATION] | mesh:PATH:MOTION (bend, twist, bulge, fast, "
                            "contact, spin, rigid) | md2:PATH | board:charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT (a "
                            "calibration take: the board moved through the stage, one pose per frame)")
        ->capture_default_str();
    subcommand_->add_option("--frames", frames_, "Number of frames")->check(CLI::PositiveNumber)->capture_default_str();
    subcommand_->add_option("--fps", fps_, "Frame rate")->check(CLI::Range(0.1, 1000.0))->capture_default_str();
    subcommand_->add_option("--seed", seed_, "Seed of every random effect")->capture_default_str();
    subcommand_->add_option("--noise", noise_, "Sensor model (noise, missing data, flying pixels, dropouts): on or off")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    subcommand_->add_option("--drop-rate", drop_rate_, "Probability that a sensor drops a frame")
        ->check(CLI::Range(0.0, 0.99))
        ->capture_default_str();
    subcommand_->add_option("--jitter-ns", jitter_ns_, "Std. dev. of each sensor's capture-time jitter, ns")
        ->check(CLI::Range(0.0, 1e8))
        ->capture_default_str();
    subcommand_->add_option("--floor", floor_, "Render the studio floor (outside the masks): on or off")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    subcommand_->add_option("--name", name_, "Sequence name (default: the subject's name)");
    subcommand_->add_flag("--jpeg", jpeg_, "Write colour as JPEG instead of PNG");
    subcommand_->add_flag("--overwrite", overwrite_, "Allow writing into a non-empty --out folder");
    subcommand_->add_option("--heldout-views", heldout_views_,
                            "Also render N noise-free colour views from cameras that are not the rig's, into "
                            "OUT/groundtruth/heldout (for holocap eval --color)")
        ->check(CLI::Range(0, 16))
        ->capture_default_str();
    subcommand_->add_option("--out", out_, "Sequence folder to write")->required();
  }

  Status Run(const GlobalOptions& global) override {
    const std::filesystem::path rig_path = ResolveInSource(rig_);
    HOLOCAP_ASSIGN_OR_RETURN(calib::Rig rig, calib::LoadRig(rig_path.string()));
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::Subject> subject, MakeTakeSubject(rig));
    const std::string name = name_.empty() ? subject->name() : name_;
    capture::StudioSimulatorOptions options;
    options.fps = fps_;
    options.seed = seed_;
    options.sensor.enabled = noise_ == "on";
    options.drop_rate = drop_rate_;
    options.jitter_ns = jitter_ns_;
    options.render_floor = floor_ == "on";
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::StudioSimulator> sim,
                             capture::StudioSimulator::Create(std::move(rig), std::move(subject), options));
    if (!global.quiet)
      std::fprintf(stderr, "simulate: %zu sensors from %s, subject %s (%zu vertices), %lld frames at %g fps -> %s\n",
                   sim->rig().sensors.size(), rig_path.string().c_str(), sim->subject().name().c_str(),
                   sim->subject().num_vertices(), static_cast<long long>(frames_), fps_, out_.c_str());
    const auto start = std::chrono::steady_clock::now();
    capture::SimulateSequenceOptions so;
    so.frames = frames_;
    so.name = name;
    so.color_jpeg = jpeg_;
    so.overwrite = overwrite_;
    so.progress = [&](int64_t done, int64_t total) {
      if (global.quiet) return;
      if (done % 10 != 0 && done != total) return;
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      std::fprintf(stderr, "simulate: frame %lld/%lld (%.1f frames/s)\n", static_cast<long long>(done),
                   static_cast<long long>(total), done / std::max(s, 1e-9));
    };
    HOLOCAP_RETURN_IF_ERROR(capture::SimulateSequence(sim.get(), out_, so));
    if (!global.quiet) std::fprintf(stderr, "simulate: wrote %s\n", out_.c_str());
    if (heldout_views_ > 0) HOLOCAP_RETURN_IF_ERROR(WriteHeldOutViews(sim->rig(), options, name, global));
    return OkStatus();
  }

  // --subject: a calibration board (board:SPEC) moves through the stage of `rig`, one pose per
  // frame (capture::CalibrationBoardPoses, seeded by --seed); anything else is MakeSubject's.
  Result<std::unique_ptr<capture::Subject>> MakeTakeSubject(const calib::Rig& rig) const {
    constexpr std::string_view kBoard = "board:";
    if (subject_.compare(0, kBoard.size(), kBoard) != 0) return capture::MakeSubject(subject_, HOLOCAP_SOURCE_DIR);
    Result<calib::BoardSpec> board = calib::ParseBoardSpec(subject_.substr(kBoard.size()));
    if (!board.ok()) return board.status().WithContext(fmt::format("--subject {}", subject_));
    Result<std::unique_ptr<capture::BoardSubject>> s = capture::BoardSubject::Create(
        *board, capture::CalibrationBoardPoses(rig, *board, static_cast<int>(frames_), static_cast<uint32_t>(seed_)), fps_);
    if (!s.ok()) return s.status().WithContext(fmt::format("--subject {}", subject_));
    return std::unique_ptr<capture::Subject>(std::move(*s));
  }

  // Ground truth for texture quality (docs/formats.md, "held-out views"): N cameras midway between
  // the rig's sensors in azimuth, 0.4 m above their mean height, looking at the stage centre at
  // 0.9 m; each is the rig's first colour camera without distortion, with its depth camera equal to
  // it, so the subject mask lands on the colour pixels. Noise-free, no floor, same times.
  Status WriteHeldOutViews(const calib::Rig& rig, capture::StudioSimulatorOptions options, const std::string& name,
                           const GlobalOptions& global) {
    double radius = 0, height = 0, azimuth0 = 0;
    for (size_t i = 0; i < rig.sensors.size(); ++i) {
      const Eigen::Vector3d c = rig.sensors[i].world_T_depth.translation();
      radius += std::hypot(c.x(), c.z()) / rig.sensors.size();
      height += c.y() / rig.sensors.size();
      if (i == 0) azimuth0 = std::atan2(c.x(), c.z());
    }
    calib::Rig heldout;
    for (int k = 0; k < heldout_views_; ++k) {
      const double a = azimuth0 + M_PI / std::max<size_t>(rig.sensors.size(), 1) + 2 * M_PI * k / heldout_views_;
      calib::Sensor s;
      s.id = fmt::format("heldout{}", k);
      s.serial = fmt::format("SIM-H{:03d}", k);
      s.color = rig.sensors.front().color.WithoutDistortion();
      s.depth = s.color;
      s.min_depth_m = 0.1;
      s.max_depth_m = 10.0;
      s.world_T_depth = capture::LookAt(Eigen::Vector3d(radius * std::sin(a), height + 0.4, radius * std::cos(a)),
                                        Eigen::Vector3d(0, 0.9, 0));
      heldout.sensors.push_back(s);
    }
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::Subject> subject, MakeTakeSubject(rig));
    options.sensor.enabled = false;
    options.render_floor = false;
    options.drop_rate = 0;
    options.jitter_ns = 0;
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::StudioSimulator> sim,
                             capture::StudioSimulator::Create(std::move(heldout), std::move(subject), options));
    capture::SimulateSequenceOptions so;
    so.frames = frames_;
    so.name = name + " (held-out views)";
    so.overwrite = true;
    so.ground_truth = false;
    const std::filesystem::path dir = std::filesystem::path(out_) / "groundtruth" / "heldout";
    HOLOCAP_RETURN_IF_ERROR(capture::SimulateSequence(sim.get(), dir, so));
    if (!global.quiet)
      std::fprintf(stderr, "simulate: wrote %d held-out views to %s\n", heldout_views_, dir.string().c_str());
    return OkStatus();
  }

 private:
  std::string rig_ = "configs/rig/studio8.yaml";
  std::string subject_ = "cesiumman";
  int64_t frames_ = 60;
  double fps_ = 30.0;
  uint64_t seed_ = 1;
  std::string noise_ = "on";
  double drop_rate_ = 0.0;
  double jitter_ns_ = 0.0;
  std::string floor_ = "on";
  std::string name_;
  bool jpeg_ = false;
  bool overwrite_ = false;
  int heldout_views_ = 0;
  std::string out_;
};

}  // namespace

std::unique_ptr<Command> AddSimulateCommand(CLI::App& app) { return std::make_unique<SimulateCommand>(app); }

}  // namespace holocap::server
