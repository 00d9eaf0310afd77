// `holocap align --sequence SEQ --frame A --to B [--correspondences none|prediction|learned|gt] [--json]
// [--backend device|host] [--schedule F,B,FINAL] [--subdivide N] [--node-spacing M] [--set K=V]`:
// warps the ground-truth mesh of frame A onto the views of frame B with solver::TrackNonRigid
// (rigid pre-alignment, forward, backward and final matching; algorithm.md §7) and scores the warped mesh against frame B's ground truth
// (core/surface_metrics: points sampled on the warped mesh → GT surface). docs/formats.md
// describes the JSON.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <unordered_map>
#include <vector>

#include "capture/sequence.h"
#include "core/mesh_subdivide.h"
#include "core/ply_io.h"
#include "core/surface_metrics.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/fusion_kernels.h"
#include "server/cli/command.h"
#include "server/pipeline.h"
#include "solver/build_graph.h"
#include "solver/correspondence_source.h"
#include "solver/heat_skinning.h"
#include "solver/learned_correspondence_source.h"
#include "solver/non_rigid_matching.h"
#include "solver/solver_kernels.h"

namespace holocap::server {
namespace {

using nlohmann::json;

double MillisecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

struct Errors {
  SurfaceMetrics surface;
  bool has_vertex = false;  // the GT meshes share vertex order (simulated takes)
  double vertex_mean_mm = 0, vertex_p95_mm = 0;
};

Result<Errors> Score(const TriangleMesh& mesh, const TriangleMesh& gt, int samples) {
  Errors e;
  Result<SurfaceDistances> d = ComputeSurfaceDistances(mesh, gt, {.num_samples = samples, .seed = 1});
  if (!d.ok()) return d.status().WithContext("scoring the warped mesh against the target ground truth");
  e.surface = SummarizeSurfaceDistances(*d);
  if (mesh.vertices.size() == gt.vertices.size()) {
    std::vector<double> dv;
    for (size_t i = 0; i < mesh.vertices.size(); ++i) dv.push_back(1e3 * (mesh.vertices[i] - gt.vertices[i]).norm());
    double sum = 0;
    for (double x : dv) sum += x;
    e.has_vertex = true;
    e.vertex_mean_mm = sum / std::max<size_t>(1, dv.size());
    e.vertex_p95_mm = Quantile(dv, 0.95);
  }
  return e;
}

json ErrorsJson(const Errors& e) {
  json j = {{"mean_mm", e.surface.accuracy_mean_mm},
            {"p95_mm", e.surface.accuracy_p95_mm},
            {"max_mm", e.surface.accuracy_max_mm},
            {"completeness_5mm", e.surface.completeness_5mm}};
  if (e.has_vertex) {
    j["vertex_mean_mm"] = e.vertex_mean_mm;
    j["vertex_p95_mm"] = e.vertex_p95_mm;
  }
  return j;
}

json SolveJson(const solver::SolveReport& r) {
  json energies = json::array(), accepted = json::array();
  for (const solver::SolveIteration& it : r.per_iteration) {
    energies.push_back(it.energy.total);
    accepted.push_back(it.accepted);
  }
  return {{"iterations", r.iterations},
          {"energies", energies},
          {"accepted", accepted},
          {"termination", solver::ToString(r.termination)},
          {"converged", r.converged},
          {"ms", r.ms},
          {"energy_initial", r.initial.total},
          {"energy_final", r.final.total},
          {"data_residuals", r.final.data_residuals},
          {"failure", r.failure}};
}

// --set NAME=VALUE: one MatchingOptions / NonRigidOptions field (see solver/non_rigid_matching.h and
// solver/non_rigid_options.h for meanings and defaults).
Status ApplySetting(const std::string& setting, solver::MatchingOptions* o, solver::LearnedMatchOptions* learned,
                    solver::BuildGraphOptions* graph, float* recovery_learned_ratio, float* wide_reach_m) {
  const size_t eq = setting.find('=');
  if (eq == std::string::npos)
    return InvalidArgumentError(fmt::format("--set {}: expected NAME=VALUE, e.g. --set reg_weight=4000", setting));
  const std::string name = setting.substr(0, eq), value = setting.substr(eq + 1);
  float* floats = nullptr;
  int* ints = nullptr;
  bool* bools = nullptr;
  if (name == "data_weight") floats = &o->solve.data_weight;
  else if (name == "corr_weight") floats = &o->solve.corr_weight;
  else if (name == "corr_tau_m") floats = &o->solve.corr_tau_m;
  else if (name == "reg_weight") floats = &o->solve.reg_weight;
  else if (name == "distance_gate_m") floats = &o->solve.distance_gate_m;
  else if (name == "normal_gate") floats = &o->solve.normal_gate;
  else if (name == "data_level") ints = &o->solve.data_level;
  else if (name == "hull_weight") floats = &o->solve.hull_weight;
  else if (name == "color_weight") floats = &o->solve.color_weight;
  else if (name == "color_tau") floats = &o->solve.color_tau;
  else if (name == "hull_radius_px") ints = &o->solve.hull_radius_px;
  else if (name == "hull_step_m") floats = &o->solve.hull_step_m;
  else if (name == "hull_carve_margin_m") floats = &o->solve.hull_carve_margin_m;
  else if (name == "hull_carve_ramp_m") floats = &o->solve.hull_carve_ramp_m;
  else if (name == "data_stride_px") ints = &o->data_stride_px;
  else if (name == "rigid_iterations") ints = &o->rigid_iterations;
  else if (name == "forward_confidence") floats = &o->forward_confidence;
  else if (name == "backward_distance_gate_m") floats = &o->backward_distance_gate_m;
  else if (name == "backward_normal_gate") floats = &o->backward_normal_gate;
  else if (name == "backward_confidence") floats = &o->backward_confidence;
  else if (name == "backward_data_weight") floats = &o->backward_data_weight;
  else if (name == "backward_point_to_plane") bools = &o->backward_point_to_plane;
  else if (name == "refresh_source") bools = &o->refresh_source;
  else if (name == "source_weight") floats = &o->source_weight;
  else if (name == "fit_gate_m") floats = &o->fit_gate_m;
  else if (name == "fit_distance_gate_m") floats = &o->fit_distance_gate_m;
  else if (name == "recovery_min_fit") floats = &o->recovery_min_fit;
  else if (name == "recovery_source_weight") floats = &o->recovery_source_weight;
  else if (name == "recovery_margin") floats = &o->recovery_margin;
  else if (name == "recovery_reg_weight") floats = &o->recovery_reg_weight;
  else if (name == "recovery_corr_tau_m") floats = &o->recovery_corr_tau_m;
  else if (name == "recovery_refresh_source") bools = &o->recovery_refresh_source;
  else if (name == "recovery_continue") bools = &o->recovery_continue;
  else if (name == "recovery_forward") ints = &o->recovery_schedule.forward;
  else if (name == "recovery_backward") ints = &o->recovery_schedule.backward;
  else if (name == "recovery_final") ints = &o->recovery_schedule.final;
  else if (name == "pairs") ints = &o->schedule.pairs;
  else if (name == "recovery_pairs") ints = &o->recovery_schedule.pairs;
  else if (name == "recovery_learned_ratio") floats = recovery_learned_ratio;
  else if (name == "wide_reach_m") floats = wide_reach_m;
  else if (name == "geodesic_ratio") floats = &graph->max_geodesic_ratio;
  else if (name == "learned_ratio") floats = &learned->ratio;
  else if (name == "learned_gate_m") floats = &learned->gate_m;
  else if (name == "learned_consistency_radius_m") floats = &learned->consistency_radius_m;
  else if (name == "learned_consistency_tol_m") floats = &learned->consistency_tol_m;
  else if (name == "learned_consistency_rel") floats = &learned->consistency_rel;
  else if (name == "learned_consistency_support") ints = &learned->consistency_support;
  else
    return InvalidArgumentError(fmt::format(
        "--set {}: unknown name '{}' (data_weight, corr_weight, corr_tau_m, reg_weight, distance_gate_m, normal_gate, data_level, "
        "hull_weight, hull_radius_px, hull_step_m, hull_carve_margin_m, hull_carve_ramp_m, color_weight, color_tau, "
        "data_stride_px, rigid_iterations, forward_confidence, backward_distance_gate_m, backward_normal_gate, "
        "backward_confidence, backward_data_weight, backward_point_to_plane, refresh_source, source_weight, "
        "fit_gate_m, fit_distance_gate_m, recovery_min_fit, recovery_source_weight, recovery_margin, recovery_reg_weight, recovery_corr_tau_m, recovery_refresh_source, recovery_continue, recovery_learned_ratio, wide_reach_m, recovery_forward, recovery_backward, geodesic_ratio, "
        "recovery_final, pairs, recovery_pairs, learned_ratio, learned_gate_m, learned_consistency_radius_m, learned_consistency_tol_m, "
        "learned_consistency_rel, learned_consistency_support)", setting, name));
  try {
    size_t used = 0;
    if (floats) *floats = std::stof(value, &used);
    if (ints) *ints = std::stoi(value, &used);
    if (bools) {
      if (value != "true" && value != "false") throw std::invalid_argument(value);
      *bools = value == "true";
      used = value.size();
    }
    if (used != value.size()) throw std::invalid_argument(value);
  } catch (const std::exception&) {
    return InvalidArgumentError(fmt::format("--set {}: '{}' is not a valid {}", setting, value,
                                            bools ? "bool (true or false)" : ints ? "integer" : "number"));
  }
  return OkStatus();
}

// --correspondences gt: the ground truth's own correspondences, for an upper bound on what any
// source could give. Simulated takes keep the vertex order across frames, so key vertex v (frame
// A's GT) belongs at vertex v of the tracked frame's GT; a pair is returned, with confidence 1,
// for every vertex whose true position has a data point within kObservedM (the rig sees it).
// Not a capture-time source: it needs the answer.
class GroundTruthSource final : public solver::CorrespondenceSource {
 public:
  static constexpr float kObservedM = 0.015f;
  std::string_view name() const override { return "gt"; }
  void SetTarget(const TriangleMesh* target) { target_ = target; }
  Status Find(const solver::CorrespondenceQuery& query, solver::Correspondences* out) const override {
    HOLOCAP_RETURN_IF_ERROR(solver::CheckCorrespondenceQuery(query, out));
    out->clear();
    if (target_ == nullptr || target_->vertices.size() != query.key_vertices.size())
      return InvalidArgumentError(fmt::format(
          "--correspondences gt: the tracked frame's ground truth has {} vertices, the key {}: the take does not "
          "keep one vertex order across frames",
          target_ == nullptr ? 0 : target_->vertices.size(), query.key_vertices.size()));
    for (size_t v = 0; v < query.key_vertices.size(); ++v) {
      const Eigen::Vector3f& x = target_->vertices[v];
      if (query.data_index->Nearest(x, kObservedM).index < 0) continue;
      out->push_back({static_cast<int32_t>(v), x, 1.0f});
    }
    return OkStatus();
  }

 private:
  const TriangleMesh* target_ = nullptr;
};

class AlignCommand final : public Command {
 public:
  explicit AlignCommand(CLI::App& app)
      : Command(app.add_subcommand("align", "Warp frame A's ground-truth mesh onto frame B's views (non-rigid) and "
                                            "score it against frame B's ground truth")) {
    subcommand_->add_option("--sequence", sequence_, "Sequence with groundtruth/mesh/ (e.g. from holocap simulate)")
        ->required();
    subcommand_->add_option("--frame", frame_, "Key frame A: its ground-truth mesh is the key model")
        ->required()
        ->check(CLI::NonNegativeNumber);
    subcommand_->add_option("--to", to_, "Target frame B: its views are the data")->required()->check(CLI::NonNegativeNumber);
    subcommand_->add_option("--correspondences", correspondences_,
                            "Correspondence source: none, prediction, learned, or gt (the ground truth's own: an "
                            "upper bound)")
        ->capture_default_str()
        ->check(CLI::Validator(
            [](std::string& v) -> std::string {
              if (v == "none" || v == "prediction" || v == "learned" || v == "gt") return "";
              return "'" + v + "' is not a correspondence source; use none, prediction, learned or gt";
            },
            "none|prediction|learned|gt"));
    subcommand_->add_option("--backend", backend_, "Linear solver: device (PCG on the OpenCL device) or host (CHOLMOD)")
        ->capture_default_str()
        ->check(CLI::IsMember({"device", "host"}));
    subcommand_->add_option("--schedule", schedule_, "LM iterations forward,backward,final")
        ->delimiter(',')
        ->expected(3)
        ->check(CLI::Range(0, 1000));
    subcommand_->add_option("--skinning", skinning_, "Vertex skinning: heat (heat diffusion, §9) or euclidean")
        ->capture_default_str()
        ->check(CLI::IsMember({"heat", "euclidean"}));
    subcommand_->add_option("--subdivide", subdivide_,
                            "Midpoint-subdivide the ground-truth meshes N times (1-to-4, same surface, one vertex "
                            "order): a key as dense as reconstruct's for the ED graph")
        ->check(CLI::Range(0, 4))
        ->capture_default_str();
    subcommand_->add_option("--node-spacing", node_spacing_m_, "ED node spacing in metres (reconstruct's graph.node_spacing_m)")
        ->check(CLI::Range(0.005, 1.0))
        ->capture_default_str();
    subcommand_->add_option("--samples", samples_, "Points sampled on each mesh for the distances")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    subcommand_->add_option("--set", settings_, "Override a matching/solver option, e.g. --set reg_weight=4000");
    subcommand_->add_flag("--track", track_,
                          "Track through every frame from A+1 to B (each starts from the previous warp, as a live "
                          "capture does) instead of aligning A to B directly");
    subcommand_->add_option("--save-mesh", save_mesh_, "Also write the warped key mesh (PLY) to this file");
    subcommand_->add_flag("--json", json_, "Print one JSON object (docs/formats.md) instead of the summary");
  }

  Status Run(const GlobalOptions& global) override {
    const auto t_start = std::chrono::steady_clock::now();
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::SequenceReader> reader, capture::SequenceReader::Open(sequence_));
    const int64_t frames = static_cast<int64_t>(reader->rows().size());
    if (frame_ >= frames)
      return InvalidArgumentError(fmt::format("--frame {}: {} has {} frames (0 … {})", frame_, sequence_, frames, frames - 1));
    if (to_ >= frames)
      return InvalidArgumentError(fmt::format("--to {}: {} has {} frames (0 … {})", to_, sequence_, frames, frames - 1));
    if (!reader->HasGroundTruthMeshes())
      return NotFoundError(fmt::format("{}: no groundtruth/mesh/ folder; align needs the ground truth of --frame and "
                                       "--to (simulate a take with holocap simulate)", sequence_));
    Result<TriangleMesh> key = reader->ReadGroundTruthMesh(frame_);
    if (!key.ok()) return key.status().WithContext(fmt::format("--frame {}: ground-truth mesh", frame_));
    Result<TriangleMesh> target = reader->ReadGroundTruthMesh(to_);
    if (!target.ok()) return target.status().WithContext(fmt::format("--to {}: ground-truth mesh", to_));
    for (int i = 0; i < subdivide_; ++i) {
      *key = SubdivideMidpoints(*key);
      *target = SubdivideMidpoints(*target);
    }
    if (subdivide_ > 0 || key->normals.size() != key->vertices.size()) key->normals = AreaWeightedNormals(*key);

    // The source's weight and the learned source's gates are reconstruct's (server/pipeline.h).
    const ReconstructOptions defaults;
    solver::MatchingOptions options;
    options.source_weight = defaults.matching.source_weight;
    options.refresh_source = defaults.matching.refresh_source;
    options.fit_gate_m = defaults.matching.fit_gate_m;
    // Recovery (step 6 of TrackNonRigid) is on here, unlike in reconstruct: align solves one pair
    // from the identity, where motion of several frames leaves limbs in a local minimum that a
    // retry gets out of: from the default passes' warp, 10 forward iterations with a second
    // learned source (ratio 0.95, below) re-queried at each and its pairs at weight 10, then 16
    // backward iterations (see the backward reach below). On the full-rig CesiumMan walk (dense key) a
    // good fit is 0.977–0.982 and every fit below 0.975 was improved by the retry
    // (docs/benchmarks.md, "#5 recovery"). reconstruct's fit sits lower (a reconstructed key at
    // solver stride 6: 0.96 on the fast take), so one absolute threshold does not serve both.
    options.recovery_min_fit = 0.975f;
    // The retry also runs once after 4 correspondence-first iterations (step 2b) and keeps the
    // better fit: the source pairs pull a limb out of the data term's basin before the data term
    // joins (docs/benchmarks.md, "#5 on real RGB-D": k+5 75 → 80 10.60 → 4.44 mm p95). 6 and 10
    // iterations each ruined one step of the grid that the fit did not catch; 4 none measured.
    options.recovery_schedule = {10, 16, 2, 4};
    options.recovery_source_weight = 10.0f;
    options.recovery_refresh_source = true;
    options.recovery_continue = true;
    options.recovery_margin = defaults.matching.recovery_margin;
    // A second hypothesis when the fit stays below recovery_min_fit: the whole track again from
    // the same start with the backward association reaching wide_reach_m instead of 5 cm
    // (data_fit keeps 5 cm, so the two fits compare), and the warp that fits better is kept. A limb
    // that swung far is left 5–20 cm off its data, where no key vertex is close enough for that
    // data to claim; with the wider reach it pulls the limb in. Which of the two is right varies
    // by step (docs/benchmarks.md, "#5 backward reach"), and the fit picks it.
    float wide_reach_m = 0.20f;
    solver::LearnedMatchOptions learned = defaults.learned;
    options.solve.backend =
        backend_ == "host" ? solver::NonRigidBackend::kHostCholmod : solver::NonRigidBackend::kDevicePcg;
    if (!schedule_.empty()) options.schedule = {schedule_[0], schedule_[1], schedule_[2]};
    // The retry's learned source matches at a looser ratio test than the default solve's (0.85):
    // more pairs, where the default ones left the limbs in the wrong basin (0 reuses the source).
    float recovery_learned_ratio = 0.95f;
    solver::BuildGraphOptions graph_options = defaults.graph;
    graph_options.node_spacing_m = node_spacing_m_;
    // The node graph drops edges between surfaces that only pass near each other (path along the
    // mesh > 2× the chord): with the Euclidean graph an arm node beside the torso, or a foot beside
    // the other shin, holds the limb back at k+4…k+5 (docs/benchmarks.md, "#5 geodesic graph").
    graph_options.max_geodesic_ratio = 2.0f;
    for (const std::string& setting : settings_)
      HOLOCAP_RETURN_IF_ERROR(
          ApplySetting(setting, &options, &learned, &graph_options, &recovery_learned_ratio, &wide_reach_m));
    if (Status s = options.Validate(); !s.ok()) return s.WithContext("--schedule / --set");
    if (!(wide_reach_m >= 0) || !std::isfinite(wide_reach_m))
      return InvalidArgumentError(
          fmt::format("--set wide_reach_m={}: must be a finite length in metres, or 0 to turn the second "
                      "hypothesis off",
                      wide_reach_m));
    if (Status s = learned.Validate(); !s.ok()) return s.WithContext("--set");
    if (Status s = graph_options.Validate(); !s.ok()) return s.WithContext("--node-spacing / --set");
    if (track_ && to_ <= frame_)
      return InvalidArgumentError(fmt::format("--track: --to ({}) must come after --frame ({})", to_, frame_));
    std::unique_ptr<solver::CorrespondenceSource> source;
    GroundTruthSource* gt_source = nullptr;
    if (correspondences_ == "gt") {
      auto gt = std::make_unique<GroundTruthSource>();
      gt_source = gt.get();
      source = std::move(gt);
    } else {
      HOLOCAP_ASSIGN_OR_RETURN(source, solver::MakeCorrespondenceSource(correspondences_, learned));
    }
    std::unique_ptr<solver::CorrespondenceSource> recovery_source;
    if (correspondences_ == "learned" && recovery_learned_ratio > 0 && options.recovery_min_fit > 0) {
      solver::LearnedMatchOptions r = learned;
      r.ratio = recovery_learned_ratio;
      if (Status s = r.Validate(); !s.ok()) return s.WithContext("--set recovery_learned_ratio");
      HOLOCAP_ASSIGN_OR_RETURN(recovery_source, solver::MakeCorrespondenceSource(correspondences_, r));
    }

    // Graph and skinning of the key mesh.
    const auto t_graph = std::chrono::steady_clock::now();
    Result<fusion::DeformationGraph> graph = solver::BuildDeformationGraph(*key, graph_options);
    if (!graph.ok()) return graph.status().WithContext(fmt::format("--frame {}: deformation graph", frame_));
    if (skinning_ == "heat") {
      if (Status s = solver::ComputeHeatSkinning(*key, {}, &*graph); !s.ok())
        return s.WithContext(fmt::format("--frame {}: heat skinning", frame_));
    }
    const double graph_ms = MillisecondsSince(t_graph);

    HOLOCAP_ASSIGN_OR_RETURN(cl::Context ctx, cl::Context::Create({.device_index = global.device}));
    HOLOCAP_ASSIGN_OR_RETURN(auto registry, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                               fusion::EmbeddedKernels(),
                                                                               solver::EmbeddedKernels()}));
    HOLOCAP_RETURN_IF_ERROR(registry->WarmUp());
    HOLOCAP_ASSIGN_OR_RETURN(const Errors before, Score(*key, *target, samples_));
    fusion::WarpField warp = fusion::WarpField::Identity(graph->num_nodes());
    const std::vector<float> key_luminance = solver::KeyLuminance(key->colors);  // E_color's (the GT's colours)
    solver::MatchingReport report;
    fusion::DeviceViews views;
    double views_ms = 0, tracked_ms = 0;
    struct {
      bool tried = false, kept = false;
      double first_fit = -1, fit = -1, ms = 0;  // fit(): the 5 cm run's, the wide run's; ms: the run not kept
    } reach;
    int tracked_iterations = 0;
    for (int64_t f = track_ ? frame_ + 1 : to_; f <= to_; ++f) {
      Result<capture::FrameSet> set = reader->ReadFrameSet(f);
      if (!set.ok()) return set.status().WithContext(fmt::format("frame {}: frame set", f));
      const auto t_views = std::chrono::steady_clock::now();
      HOLOCAP_RETURN_IF_ERROR(fusion::BuildViews(*registry, *set, reader->rig(), {}, &views));
      HOLOCAP_RETURN_IF_ERROR(registry->context().Finish());
      views_ms = MillisecondsSince(t_views);
      TriangleMesh frame_gt;  // --correspondences gt: the tracked frame's ground truth
      if (gt_source != nullptr) {
        if (f == to_) {
          gt_source->SetTarget(&*target);
        } else {
          Result<TriangleMesh> m = reader->ReadGroundTruthMesh(f);
          if (!m.ok()) return m.status().WithContext(fmt::format("frame {}: ground-truth mesh", f));
          frame_gt = std::move(*m);
          for (int i = 0; i < subdivide_; ++i) frame_gt = SubdivideMidpoints(frame_gt);
          gt_source->SetTarget(&frame_gt);
        }
      }
      const fusion::WarpField start = warp;
      HOLOCAP_RETURN_IF_ERROR(solver::TrackNonRigid(*registry, key->vertices, key->normals, *graph, views,
                                                    source.get(), options, &warp, &report, nullptr,
                                                    recovery_source.get(), key_luminance));
      tracked_ms += report.ms;
      tracked_iterations += report.iterations;
      reach = {};
      if (wide_reach_m > 0 && options.recovery_min_fit > 0 && report.failure.empty() &&
          report.fit() < options.recovery_min_fit) {
        solver::MatchingOptions wide = options;
        wide.backward_distance_gate_m = wide_reach_m;
        fusion::WarpField wide_warp = start;
        solver::MatchingReport wide_report;
        HOLOCAP_RETURN_IF_ERROR(solver::TrackNonRigid(*registry, key->vertices, key->normals, *graph, views,
                                                      source.get(), wide, &wide_warp, &wide_report, nullptr,
                                                      recovery_source.get(), key_luminance));
        tracked_ms += wide_report.ms;
        tracked_iterations += wide_report.iterations;
        reach = {.tried = true, .first_fit = report.fit(), .fit = wide_report.fit(), .ms = wide_report.ms};
        if (wide_report.failure.empty() && wide_report.fit() > report.fit()) {
          reach.kept = true;
          reach.ms = report.ms;  // the other run's
          warp = wide_warp;
          report = std::move(wide_report);
        }
      }
      spdlog::debug("align: frame {}: {} iterations, {:.0f} ms{}", f, report.iterations, report.ms,
                    report.failure.empty() ? "" : ", failed: " + report.failure);
      if (!report.failure.empty()) break;
    }
    TriangleMesh warped = *key;
    for (size_t v = 0; v < key->vertices.size(); ++v) {
      warped.vertices[v] = fusion::WarpPoint(*graph, warp, graph->vertex_nodes[v], graph->vertex_weights[v], key->vertices[v]);
      warped.normals[v] = fusion::WarpNormal(warp, graph->vertex_nodes[v], graph->vertex_weights[v], key->normals[v]);
    }
    HOLOCAP_ASSIGN_OR_RETURN(const Errors after, Score(warped, *target, samples_));
    if (!save_mesh_.empty()) {
      if (Status s = WritePly(warped, save_mesh_); !s.ok()) return s.WithContext("--save-mesh");
    }

    json backward = json::array();
    for (const solver::SolveReport& r : report.backward) backward.push_back(SolveJson(r));
    json out = {{"format", "holocap-align"},
                {"version", 1},
                {"sequence", sequence_},
                {"frame", frame_},
                {"to", to_},
                {"correspondences", correspondences_},
                {"backend", backend_},
                {"device", ctx.info().name},
                {"schedule", {{"forward", options.schedule.forward}, {"backward", options.schedule.backward},
                              {"final", options.schedule.final}}},
                {"mean_mm", after.surface.accuracy_mean_mm},
                {"p95_mm", after.surface.accuracy_p95_mm},
                {"iterations", report.iterations},
                {"converged", report.converged},
                {"data_fit", report.data_fit},
                {"recovery", {{"tried", report.recovery_tried}, {"kept", report.recovered},
                              {"pairs_first", report.recovery_pairs_first},
                              {"fit", report.recovery_fit}, {"ms", report.recovery_ms}}},
                {"reach", {{"tried", reach.tried}, {"kept", reach.kept}, {"gate_m", wide_reach_m},
                           {"first_fit", reach.first_fit}, {"fit", reach.fit}, {"other_ms", reach.ms}}},
                {"ms", report.ms},
                {"failure", report.failure},
                {"after", ErrorsJson(after)},
                {"before", ErrorsJson(before)},
                {"graph", {{"nodes", graph->num_nodes()}, {"vertices", key->vertices.size()},
                           {"node_spacing_m", graph->node_spacing_m}, {"skinning", skinning_}, {"ms", graph_ms}}},
                {"views", {{"count", views.views.size()}, {"ms", views_ms}, {"data_points", report.data_points}}},
                {"rigid", {{"applied", report.rigid.applied}, {"iterations", report.rigid.iterations},
                           {"inliers", report.rigid.inliers}, {"rms_mm", 1e3 * report.rigid.rms_m},
                           {"message", report.rigid.message}}},
                {"pairs", {{"source", report.source_pairs}, {"forward", report.forward_pairs},
                           {"backward", report.backward_pairs}, {"backward_vertices", report.backward_vertices}}},
                {"passes", {{"forward", SolveJson(report.forward)}, {"backward", backward},
                            {"final", SolveJson(report.final)}}},
                {"tracked", {{"frames", track_ ? to_ - frame_ : 1}, {"iterations", tracked_iterations},
                             {"ms", tracked_ms}}},
                {"total_ms", MillisecondsSince(t_start)}};
    if (report.pairs.iterations > 0) out["passes"]["pairs"] = SolveJson(report.pairs);
    if (json_) {
      std::printf("%s\n", out.dump().c_str());
    } else {
      std::printf("align: frame %lld -> %lld of %s, %d nodes, %zu vertices, %s correspondences, %s backend\n",
                  static_cast<long long>(frame_), static_cast<long long>(to_), sequence_.c_str(), graph->num_nodes(),
                  key->vertices.size(), correspondences_.c_str(), backend_.c_str());
      std::printf("align: before: mean %.2f mm, p95 %.2f mm\n", before.surface.accuracy_mean_mm,
                  before.surface.accuracy_p95_mm);
      std::printf("align: after:  mean %.2f mm, p95 %.2f mm (%d LM iterations, %s, %.0f ms)\n",
                  after.surface.accuracy_mean_mm, after.surface.accuracy_p95_mm, report.iterations,
                  report.converged ? "converged" : "not converged", report.ms);
      std::printf("align: pairs: source %d, forward %d, backward %d (on %d vertices)\n", report.source_pairs,
                  report.forward_pairs, report.backward_pairs, report.backward_vertices);
      if (report.recovery_tried)
        std::printf("align: data fit %.4f < %.3f: recovery fit %.4f, %s (%.0f ms)\n", report.data_fit,
                    options.recovery_min_fit, report.recovery_fit, report.recovered ? "kept" : "not kept",
                    report.recovery_ms);
      else
        std::printf("align: data fit %.4f\n", report.data_fit);
      if (reach.tried)
        std::printf("align: fit %.4f < %.3f: with a %.0f cm backward reach %.4f, %s\n", reach.first_fit,
                    options.recovery_min_fit, 100 * wide_reach_m, reach.fit, reach.kept ? "kept" : "not kept");
    }
    std::fflush(stdout);
    if (!report.failure.empty()) return UnavailableError(fmt::format("alignment failed: {}", report.failure));
    return OkStatus();
  }

 private:
  std::string sequence_;
  int64_t frame_ = 0;
  int64_t to_ = 0;
  std::string correspondences_ = ReconstructOptions{}.correspondences;
  std::string backend_ = "device";
  std::vector<int> schedule_;
  std::string skinning_ = "heat";
  int samples_ = 20000;
  float node_spacing_m_ = ReconstructOptions{}.graph.node_spacing_m;
  int subdivide_ = 0;
  std::vector<std::string> settings_;
  bool track_ = false;
  std::string save_mesh_;
  bool json_ = false;
};

}  // namespace

std::unique_ptr<Command> AddAlignCommand(CLI::App& app) { return std::make_unique<AlignCommand>(app); }

}  // namespace holocap::server
