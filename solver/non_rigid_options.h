// NonRigidOptions and SolveReport: the settings and the outcome of the non-rigid embedded-
// deformation solve (solver/align_non_rigid.h; algorithm.md §4–§6).
//
// Energy, with ṽ the warped key vertex (world/data frame), p, n_d the associated data point and
// normal (world frame), q a correspondence target, f_ij the ARAP edge residual of §5.5:
//   E = λ_d Σ_(m,view) (n_dᵀ(p − ṽ_m))²                          E_data, gated (§5.1)
//     + λ_c Σ_pairs c_m φ(‖ṽ_m − q_m‖², τ_c)                     E_corr, point-to-point (§5.1, §5.3)
//     + λ_r Σ_(i→j) w_ij φ(‖f_ij‖², τ_r)                         E_reg, both directions (§5.5)
//     + λ_h Σ_(m without a data residual) H(ṽ_m)²                 E_hull (§2.2, §5.2)
//     + λ_col Σ_(m,view) φ((I(π(ṽ_m)) − c_m)², τ_col)              E_color (§5.4), where E_data matched
// φ(s, τ) = s(1 − s/(2τ²)) for s < τ², else τ²/2 (§5.9). H is the soft visual hull of the views,
// evaluated in image space (solver/kernels/non_rigid_device.cl, "E_hull"): 0 inside every view's
// silhouette and behind its observed depth, rising towards 1 outside; its gradient is taken by
// central differences, as F4D does on its 1 cm grid. E_color compares the view's luminance at the
// pixel the data term associated with the key vertex's own (fused) luminance c_m, with the
// Jacobian from the view's intensity gradient (∂I/∂u · ∂π/∂X, §5.4 [lit]); only vertices that
// carry a luminance (NonRigidProblem::intensities) and pixels with colour take part.
//
// Weights (§5.8). F4D's weights are per cm² of squared distance; in metres every distance term's
// weight is multiplied by 10⁴ (§5.8 "Changing units"). Only ratios matter to the minimiser and the
// LM damping is relative (§6), so the overall scale is free; keeping F4D's scale makes the energies
// comparable with its logs.
#pragma once

#include <string>
#include <vector>

#include "core/status.h"

namespace holocap::solver {

enum class NonRigidBackend {
  kDevicePcg,    // JᵀJ/Jᵀr assembled on the OpenCL device, block-Jacobi PCG, LM decisions on device
  kHostCholmod,  // the same normal equations assembled on the host (double), CHOLMOD supernodal LLᵀ
};

struct NonRigidOptions {
  NonRigidBackend backend = NonRigidBackend::kDevicePcg;

  // --- Term weights (metres; see the header comment) ---
  // λ_d: F4D w_data = 0.2/N_cams · vox²/0.4² = 0.039 per cm² at vox 0.5 cm, N = 8 → 390 per m².
  float data_weight = 390.0f;
  // λ_c: dense point-to-point pairs. F4D's w_keypts is 0 (its sparse key points are off); M2F gives
  // no value. [proposal] the data weight, so one correspondence weighs like one data residual per m².
  float corr_weight = 390.0f;
  float corr_tau_m = 0.20f;  // τ_c of φ: F4D's key-point τ, 20 cm (§5.3)
  // λ_r: F4D w_reg = 4 per cm² (key→data) would be 4·10⁴ per m². Rescaled for 6-DoF nodes
  // [proposal, measured]: a rotation-only node cannot absorb stretch and shear in its affine A_k as
  // F4D's 12-DoF nodes do (there E_rot, not E_reg, pays for them), so ARAP must, and F4D's value
  // over-stiffens: the bent-cylinder test (tests/solver/align_non_rigid_test.cc, 30° over 30 cm,
  // ±8.7 % fibre stretch) lands at 2.0 mm mean / 5.9 mm p95 with 4·10⁴ and 0.7 / 3.0 mm with 4·10³.
  float reg_weight = 4.0e3f;
  float reg_sigma_m = 0.05f;  // σ_n of w_ij = exp(−‖(g_i+t_i⁰) − (g_j+t_j⁰)‖²/(2σ_n²)): 5 cm key→data
  float reg_tau_m = 0.02f;    // τ_reg: 2 cm
  // λ_h: H is unitless, so F4D's w_hull = w_data = 0.039 (per cm² for the data term) stays 0.039:
  // H = 1 weighs like a 1 cm point-to-plane residual (§5.8 "Changing units"). 0 (the default)
  // turns E_hull off and nothing of it runs: F4D's 0.039 helped the sparser rigs and hurt the full
  // studio8 walk [measured, docs/benchmarks.md "solver: #5 visual hull and colour term"].
  float hull_weight = 0.0f;
  int hull_radius_px = 4;            // box radius of the 3 filter rounds at data_level (1 … 7)
  float hull_step_m = 0.01f;         // central-difference step of ∇H: F4D's 1 cm hull grid
  float hull_carve_margin_m = 0.03f; // space this far in front of the observed depth is free …
  float hull_carve_ramp_m = 0.03f;   // … fully over this length ([proposal]: ~3σ of the noise at 2.5 m)
  // λ_col: [proposal, §5.4] the rigid tracker's photometric scale, 0.1 m per unit of luminance
  // (Kintinuous), so λ_col = λ_d · 0.1² = 3.9; 0 (the default) turns E_color off: neutral or worse
  // at 0.39 and 3.9 [measured, docs/benchmarks.md "solver: #5 visual hull and colour term"].
  float color_weight = 0.0f;
  float color_tau = 0.1f;     // τ_col of φ, in luminance (0 … 1): a pixel off by more is an outlier

  // --- Data association gates (§5.1, F4D values in metres) ---
  int data_level = 0;                  // pyramid level of fusion::DeviceView::levels used
  float min_camera_depth_m = 0.001f;   // X_z > 0.1 cm
  float visibility_slack_m = 0.005f;   // visible if depth < z-buffer + 0.5 cm
  float distance_gate_m = 0.05f;       // μ_align: ‖p − ṽ‖ < 5 cm
  float normal_gate = 0.6f;            // ñ·n_d > 0.6 (NORMAL_CHECK_THRES)
  // The per-view z-buffer of the warped key mesh splats each warped vertex into the
  // (2r+1)×(2r+1) pixels around its projection, so a surface sampled more sparsely than the
  // pixels still hides what is behind it. 1 → 3×3.
  int zbuffer_splat_radius_px = 1;

  // --- Levenberg–Marquardt (§6) ---
  int max_iterations = 10;                // LM iterations (accepted or rejected steps)
  double initial_mu = 1e-3;               // μ₀, relative to the mean diagonal per parameter slot
  double relative_decrease_tol = 1e-6;    // stop when an accepted step's (E − E')/E, or the
                                          // predicted decrease / E, falls below this
  int max_consecutive_rejections = 8;     // μ grows 2, 4, 8, … ×; stop after this many in a row
  int pcg_iterations = 30;                // device backend: PCG iterations per LM step, from x = 0
                                          // (30: the same final cost in half the LM steps of 10,
                                          // docs/benchmarks.md "solver: non-rigid solve")
  // Device backend: graphs of at most this many nodes run the PCG loop as one single-work-group
  // kernel (pcg_fused) instead of 6 launches per iteration; the same arithmetic (tested bit for
  // bit), for problems where the launches cost more than the work [measured, docs/benchmarks.md].
  int pcg_fused_max_nodes = 256;
  // Device backend: nr_assemble's work-group (one per 6×6 block; a power of two, 1 … 256). 0 picks
  // by device type: 64 work-items on a GPU; 16 on a CPU, where PoCL runs a group's work-items as a
  // loop and the 42-float tree reduction over idle ones cost more than it saved [measured,
  // docs/benchmarks.md "Where `track` goes"]. Any size gives the same sums up to float rounding.
  int assemble_group = 0;

  // kInvalidArgument naming the field.
  Status Validate() const;
};

// Energies of one evaluation (already weighted: the sum is the LM cost).
struct TermEnergies {
  double data = 0, corr = 0, reg = 0, hull = 0, color = 0;
  double total = 0;
  int data_residuals = 0;  // valid (vertex, view) associations
};

struct SolveIteration {
  TermEnergies energy;         // of the candidate evaluated in this iteration
  double mu = 0;               // the damping used for the step
  double predicted_decrease = 0;
  bool accepted = false;
};

enum class SolveTermination {
  kNotRun,          // invalid or empty input; see failure
  kConverged,       // relative (actual or predicted) decrease below relative_decrease_tol
  kNoProgress,      // max_consecutive_rejections steps in a row failed to decrease the cost
  kMaxIterations,   // the iteration cap stopped it; the warp is the last accepted estimate
  kFailed,          // a non-finite cost or step, or a linear solver failure; see failure
};

struct SolveReport {
  bool converged = false;  // kConverged or kNoProgress (a local minimum at the working precision)
  SolveTermination termination = SolveTermination::kNotRun;
  int iterations = 0;      // LM iterations run (accepted + rejected)
  TermEnergies initial;    // at the start warp
  TermEnergies final;      // at the returned warp
  std::vector<SolveIteration> per_iteration;
  double ms = 0;           // wall time of the call
  std::string failure;     // why the solve failed or was not run; empty otherwise
  // The damping the next LM step would use (μ after the last step's update: shrunk after an accepted
  // step, grown after a rejected one); 0 when no step ran. TrackNonRigid's re-associating passes,
  // one LM iteration per call, start the call after a rejected step from it.
  double next_mu = 0;
};

const char* ToString(SolveTermination termination);

}  // namespace holocap::solver
