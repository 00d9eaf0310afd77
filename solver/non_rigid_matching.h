// TrackNonRigid: one frame of key→data non-rigid tracking with forward, backward and final matching
// (algorithm.md §7, M2F Sec. 3.2.1), on top of AlignNonRigid (solver/align_non_rigid.h):
//
//   0. data:     the views' data level is downloaded once; the data cloud (solver/data_cloud.h) is
//                every data_stride_px-th valid pixel of every view, world frame, with normals.
//   1. rigid:    warp->global by multi-view point-to-plane ICP of the warped key vertices against
//                the data cloud (closest point in a k-d tree, distance gate shrinking from
//                rigid_gate_start_m to rigid_gate_end_m, normal gate), on the host (§4: "solved
//                first by rigid ICP against all views").
//   2. source:   the CorrespondenceSource's pairs at the pre-aligned warp (solver/correspondence_source.h).
//   2b. pairs:   with schedule.pairs > 0 and source pairs, that many LM iterations on the pairs and
//                ARAP alone (no data, hull or colour term). A data term associated at a start far
//                from the data (motion beyond its 5 cm gate) claims the wrong surface and holds the
//                warp in that basin against correct pairs; solved first without it, the warp
//                reaches the pairs' basin, where the forward pass's data term refines it (real
//                DeepDeform take: docs/benchmarks.md, "#5 on real RGB-D"). Off by default.
//   3. forward:  `schedule.forward` LM iterations of the key→data solve (data + source pairs + ARAP);
//                with a source and refresh_source, one iteration per call and the source re-queried
//                at each new estimate (non-rigid ICP), so closest-point pairs follow the surface.
//                After an accepted step the next call starts from initial_mu (new pairs, a new
//                energy); after a rejected one from the damping it left (SolveReport::next_mu), so
//                the step is retried with more damping instead of repeated unchanged.
//                C_f: each key vertex's projective data match after convergence (the §5.1 gates of
//                AssociateData; of its views, the data point nearest to ṽ). Its target is the foot of
//                ṽ on the data tangent plane, ṽ + n_d n_dᵀ(p − ṽ): the point-to-plane match made a
//                point-to-point pair without the up-to-½-pixel tangential error of p itself.
//   4. backward: on a copy of the forward warp, `schedule.backward` iterations of: associate every
//                data point q to its closest warped key vertex r (k-d tree, distance and normal
//                gates), then one LM iteration that pulls each r to the mean of its q (the reversed
//                pairs, weight backward_data_weight on the key→data data term, 0 by default so the
//                pass is data→reference only; damping carried over a rejection as in forward).
//                C_b: the association after the last iteration.
//   5. final:    `schedule.final` LM iterations from the forward warp with C_f and reversed C_b
//                (r_n → mean q_n) as point-to-point pairs, plus data and ARAP.
//   6. recovery: the fit of the result (data_fit: the share of data points within fit_gate_m of a
//                warped key vertex's plane, normal-gated) is measured; below recovery_min_fit, steps
//                3–5 run again, from the pre-aligned warp or (recovery_continue) from the result,
//                with a longer forward pass, the source pairs weighed harder and optionally
//                re-queried (recovery_schedule, recovery_source_weight, recovery_refresh_source),
//                and the result with the higher fit is kept (with recovery_schedule.pairs > 0 the
//                retry runs twice, without and with step 2b, and the best of the three is kept).
//                Large motion leaves limbs in a local minimum of the data term that only the
//                source pairs pull out of; on small motion
//                the default run fits as well or better at half the cost (docs/benchmarks.md,
//                "#5 recovery").
// *warp receives the final estimate.
//
// Versus the paper / §7's proposal: the backward pass uses the data cloud, not a marching-cubes
// data mesh of a current-depth-only TSDF, and it moves the key warp with data→key closest-point
// pairs rather than solving a second ED graph G_b on the data mesh; its residual is point-to-point
// to the Voronoi mean of the data points claiming a key vertex (the mean of a curved patch lies up
// to κd²/2 inside the surface, ~0.5 mm for 1 cm cells on a 5 cm radius). No colour or hull term
// (NonRigidOptions). The association steps (rigid ICP, C_f, C_b, the prediction source) run on the
// host between device solves; each AlignNonRigid call re-uploads its inputs.
//
// Failure: a failed forward or final solve (AlignNonRigid's report semantics: no data, degenerate
// graph, non-finite cost) gives report->failure and leaves *warp at the last good estimate (the
// pre-aligned warp if forward failed). A failed or empty backward pass is not fatal: the final
// solve runs with C_f alone.
//
// Example usage:
//   fusion::WarpField warp = previous;    // or WarpField::Identity(graph.num_nodes())
//   HOLOCAP_ASSIGN_OR_RETURN(auto source, solver::MakeCorrespondenceSource("prediction"));
//   solver::MatchingReport report;
//   HOLOCAP_RETURN_IF_ERROR(solver::TrackNonRigid(registry, mesh.vertices, mesh.normals, graph, views,
//                                                 source.get(), {}, &warp, &report));
#pragma once

#include <Eigen/Core>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/cl/program_registry.h"
#include "core/image.h"
#include "fusion/deformation_graph.h"
#include "fusion/device_views.h"
#include "fusion/warp_field.h"
#include "solver/correspondence_source.h"
#include "solver/correspondences.h"
#include "solver/data_cloud.h"
#include "solver/non_rigid_options.h"
#include "solver/non_rigid_problem.h"

namespace holocap::solver {

class NonRigidSolver;

// LM iterations per pass; M2F's 3 forward + 2 backward + 2 final [paper]. 0 skips a pass (the
// final pass then returns the forward result). `pairs` (0 by default, not a pass of the paper):
// LM iterations on the source pairs and ARAP alone, before forward (step 2b).
struct MatchingSchedule {
  int forward = 3;
  int backward = 2;
  int final = 2;
  int pairs = 0;
};

struct MatchingOptions {
  MatchingSchedule schedule;
  // Energy, gates and backend of every solve; max_iterations is replaced per pass by the schedule.
  NonRigidOptions solve;

  // --- Data cloud ---
  int data_stride_px = 2;  // every n-th pixel in x and y of solve.data_level

  // --- Rigid pre-alignment (host point-to-plane ICP, closest points) ---
  int rigid_iterations = 10;          // 0 keeps warp->global
  float rigid_gate_start_m = 0.10f;   // distance gate of the first iteration …
  float rigid_gate_end_m = 0.03f;     // … shrinking geometrically to this at the last
  float rigid_normal_gate = 0.5f;     // ñ·n_d
  int rigid_min_inliers = 100;        // fewer: the pre-alignment is skipped (report.rigid.applied false)
  int rigid_vertex_stride = 2;        // every n-th key vertex takes part

  // --- Forward pass ---
  // Re-query the CorrespondenceSource before every forward LM iteration (non-rigid ICP: the
  // forward pass becomes `forward` one-iteration solves); false: once, at the pre-aligned warp.
  bool refresh_source = true;
  // Multiplies the confidence of every source pair: the source's weight against the data term
  // (a pair weighs source_weight · confidence · corr_weight).
  float source_weight = 1.0f;
  // C_f
  float forward_confidence = 1.0f;

  // --- Backward pass ---
  float backward_distance_gate_m = 0.05f;  // ‖q − ṽ_r‖ (μ_align of §5.1)
  float backward_normal_gate = 0.6f;       // n_q·ñ_r
  float backward_confidence = 1.0f;        // of a reversed pair (per key vertex)
  float backward_data_weight = 0.0f;       // λ_d in the backward LM steps (0: data→reference only)
  // The reversed pair's target for key vertex r claimed by data points q_i: false, their mean
  // (r → q of §7, tangential pull included); true, the point-to-plane foot along the warped key
  // normal, ṽ_r + ñ_r · mean_i ñ_rᵀ(q_i − ṽ_r) (no tangential pull, so no bias where only part of
  // r's cell is observed).
  bool backward_point_to_plane = false;

  // --- Fit of the result (MatchingReport::data_fit) ---
  float fit_gate_m = 0.01f;  // a data point is explained within this of a warped key vertex's plane
  // … when that vertex, its nearest, lies within this distance (the association's reach,
  // backward_distance_gate_m, may be wider: the fit does not change with it).
  float fit_distance_gate_m = 0.05f;

  // --- Recovery from a poor fit (step 6: large motion) ---
  // When the result explains less than recovery_min_fit of the data (MatchingReport::data_fit), the
  // passes run again (from the pre-aligned warp, or with recovery_continue from the result) with
  // recovery_schedule, the source pairs weighed by recovery_source_weight and, with
  // recovery_refresh_source, re-queried before each forward iteration; the retry's warp is kept if
  // its fit is higher by more than recovery_margin. 0 disables (the library's and reconstruct's
  // default; holocap align enables it).
  float recovery_min_fit = 0.0f;
  MatchingSchedule recovery_schedule{6, 2, 2};
  float recovery_source_weight = 10.0f;
  bool recovery_refresh_source = false;
  bool recovery_continue = false;
  float recovery_margin = 0.002f;
  // The retry's as-rigid-as-possible weight (solve.reg_weight when 0). Measured softer on the
  // CesiumMan walk's large steps, it did not help with the geodesic graph, so nothing sets it by
  // default (docs/benchmarks.md, "#5 recovery", "#5 geodesic graph").
  float recovery_reg_weight = 0.0f;
  // The retry's correspondence kernel width τ_c (solve.corr_tau_m when 0). At 1 m it brought a
  // swinging foot closer on some large steps and made others worse, so nothing sets it by default
  // (docs/benchmarks.md, "#5 geodesic graph", "#5 backward reach").
  float recovery_corr_tau_m = 0.0f;

  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct RigidPreAlignReport {
  bool applied = false;   // warp->global was updated
  int iterations = 0;
  int inliers = 0;        // of the last iteration
  double rms_m = 0;       // point-to-plane RMS of the last iteration's inliers (before its step)
  std::string message;    // why it was skipped
};

struct MatchingReport {
  RigidPreAlignReport rigid;
  int data_points = 0;                  // the data cloud
  int source_pairs = 0;                 // from the CorrespondenceSource
  SolveReport pairs;                    // step 2b (empty when schedule.pairs is 0 or there are no pairs)
  SolveReport forward;
  int forward_pairs = 0;                // |C_f|
  std::vector<SolveReport> backward;    // one per backward iteration
  int backward_pairs = 0;               // |C_b|: data points matched to a key vertex
  int backward_vertices = 0;            // key vertices with reversed pairs
  SolveReport final;
  int iterations = 0;                   // LM iterations of every pass
  bool converged = false;               // the final solve's (or forward's when final is 0) flag
  // The observed fit of steps 3–5's warp (DataFit): the share of data points within fit_gate_m of
  // the warped key surface; -1 if not reached.
  double data_fit = -1;
  bool recovery_tried = false;          // step 6 ran (data_fit was below recovery_min_fit)
  bool recovered = false;               // and its warp was kept (the passes' fields are the retry's)
  double recovery_fit = -1;             // the retry's DataFit (the kept one's, or the best)
  bool recovery_pairs_first = false;    // the kept retry ran step 2b (recovery_schedule.pairs)
  double recovery_ms = 0;               // wall time of the retry
  // The fit of *warp: recovery_fit when recovered, otherwise data_fit.
  double fit() const { return recovered ? recovery_fit : data_fit; }
  double ms = 0;                        // wall time of TrackNonRigid
  std::string failure;                  // why tracking failed; empty otherwise
};

// Multi-view rigid pre-alignment of step 1: updates warp->global. Reads only the key surface and
// the data. Errors only for inconsistent inputs (kInvalidArgument).
[[nodiscard]] Status PreAlignRigid(std::span<const Eigen::Vector3f> key_vertices,
                                   std::span<const Eigen::Vector3f> key_normals, const fusion::DeformationGraph& graph,
                                   const DataCloud& data, const PointIndex& data_index, const MatchingOptions& options,
                                   fusion::WarpField* warp, RigidPreAlignReport* report);

// C_f of step 3 at `warp` (problem.views, vertices, normals, graph and options as for AlignNonRigid).
Correspondences ForwardCorrespondences(const NonRigidProblem& problem, const fusion::WarpField& warp,
                                       float confidence);

// C_b of step 4 at `warp`: per data point, the key vertex it matched (−1: none).
struct BackwardMatches {
  std::vector<int32_t> vertex;  // #data points
  int matched = 0;
};
BackwardMatches MatchBackward(const NonRigidProblem& problem, const fusion::WarpField& warp, const DataCloud& data,
                              const MatchingOptions& options);
// The reversed pairs: for each key vertex claimed by ≥ 1 data point, target = the mean of its points,
// or with `plane` (MatchingOptions::backward_point_to_plane) the foot at `warp`.
// MatchingReport::data_fit of `warp`: the share of data points whose closest warped key vertex
// lies within fit_distance_gate_m, faces the same way (backward_normal_gate) and has the point
// within fit_gate_m of its tangent plane (so the share does not depend on the vertex spacing);
// 0 for an empty cloud.
double DataFit(const NonRigidProblem& problem, const fusion::WarpField& warp, const DataCloud& data,
               const MatchingOptions& options);
Correspondences ReverseBackwardMatches(const BackwardMatches& matches, const DataCloud& data, float confidence);
Correspondences ReverseBackwardMatchesToPlane(const NonRigidProblem& problem, const fusion::WarpField& warp,
                                              const BackwardMatches& matches, const DataCloud& data, float confidence);

// Steps 0–5. `source` may be null (no pairs). Errors (Status) as AlignNonRigid's, plus
// kInvalidArgument for options; failed tracking is report->failure, not an error.
// `solver_cache` (optional) keeps the NonRigidSolver of this key surface and graph across calls:
// null inside, one is created there and kept; otherwise it is reused, so a tracker calling once per
// frame builds and uploads the key's block structure once per key instead of once per frame. The
// caller resets it when the key surface or graph changes (one whose vertex or node count differs
// is replaced here). `recovery_source` (optional) gives step 6's pairs: queried at the retry's
// start and, with recovery_refresh_source, before each of its forward iterations; null: the
// retry reuses step 2's pairs of `source` (and re-queries `source`). `key_intensity` (optional):
// #V key luminances for E_color (options.solve.color_weight; KeyLuminance makes them from colours).
[[nodiscard]] Status TrackNonRigid(cl::ProgramRegistry& registry, std::span<const Eigen::Vector3f> key_vertices,
                                   std::span<const Eigen::Vector3f> key_normals, const fusion::DeformationGraph& graph,
                                   const fusion::DeviceViews& views, const CorrespondenceSource* source,
                                   const MatchingOptions& options, fusion::WarpField* warp, MatchingReport* report,
                                   std::unique_ptr<NonRigidSolver>* solver_cache = nullptr,
                                   const CorrespondenceSource* recovery_source = nullptr,
                                   std::span<const float> key_intensity = {});

// The luminance E_color compares, 0.299 R + 0.587 G + 0.114 B in [0, 1] as the views' intensity
// (fusion's color_to_intensity), of each colour; empty when `colors` is.
std::vector<float> KeyLuminance(std::span<const Rgb8> colors);

}  // namespace holocap::solver
