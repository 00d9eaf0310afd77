// AlignRigid: frame-to-model rigid tracking on the OpenCL device (solver/kernels/align_rigid.cl):
// projective point-to-plane ICP (KinectFusion) combined with a dense photometric term
// (Kintinuous' combined ICP + RGB-D cost; Meilland–Comport's direct intensity alignment), coarse to
// fine over the 3 pyramid levels. Per iteration the 6×6 normal equations are reduced on the device
// (work-group tree reduction in local memory, then a kernel summing the partials), solved on the
// device (damped Cholesky in double when the device has cl_khr_fp64) and the pose in the device
// state is updated with the SE(3) exponential: no host round trip until the last iteration.
//
// Cost, with T = reference_T_live (reference = the camera the model maps were raycast from):
//   E(T) = Σ_icp (n_m·(T v − m))² + λ² Σ_photo (I_live(π(T⁻¹ m)) − I_model(m))²
// λ = photometric_weight, in metres per unit intensity: an intensity error of 0.01 (on [0, 1])
// weighs as much as λ·0.01 m of point-to-plane error. The default λ = 0.1 is Kintinuous' weight of
// the RGB-D term relative to ICP (w_rgbd = 0.1) and matches ~2 mm depth noise against ~0.02
// intensity noise; set 0 for ICP alone.
//
// Failure (report.state = kLost; *world_T_camera is then left as passed in, the last good pose):
//   - fewer than min_inliers ICP inliers at the finest level (e.g. an all-zero depth frame);
//   - the finest level's final JᵀJ is ill-conditioned: λ_min/λ_max < min_eigenvalue_ratio (the
//     null space of a plane without texture, a corridor), computed on the host with Eigen after the
//     last iteration, with translation scaled by 1/scene_scale_m so the ratio is unit-free;
//   - a device solve was refused at the finest level or the pose is not finite.
//
// Example usage:
//   std::array<fusion::RaycastMaps, fusion::kPyramidLevels> model;
//   HOLOCAP_RETURN_IF_ERROR(fusion::Raycast(registry, volume, live.levels[0].camera, world_T_last, {}, &model[0]));
//   HOLOCAP_RETURN_IF_ERROR(fusion::BuildRaycastPyramid(registry, model[0], {}, &model));
//   Transform world_T_camera = world_T_last;
//   solver::AlignRigidReport report;
//   HOLOCAP_RETURN_IF_ERROR(solver::AlignRigid(registry, live.levels, model, {}, &world_T_camera, &report));
//   if (report.state == solver::TrackingState::kLost) { /* keep world_T_last, skip fusion */ }
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>

#include "core/cl/program_registry.h"
#include "core/se3.h"
#include "fusion/device_views.h"
#include "fusion/raycast.h"

namespace holocap::solver {

enum class TrackingState { kOk, kLost };

struct AlignRigidOptions {
  // Gauss-Newton iterations per level, index 0 = finest (KinectFusion: 10, 5, 4 fine → coarse).
  std::array<int, fusion::kPyramidLevels> iterations = {10, 5, 4};
  // ICP distance gate per level (metres): 10 cm at the coarsest, tighter when finer.
  std::array<float, fusion::kPyramidLevels> distance_gate_m = {0.03f, 0.06f, 0.10f};
  float normal_angle_gate_deg = 20.0f;  // live vs model normal
  // Photometric term: λ (see the header comment); 0 disables it.
  float photometric_weight = 0.1f;
  float photometric_depth_gate_m = 0.03f;  // the warped model point must be this close to the live depth
  float photometric_max_residual = 0.3f;   // intensity outliers (specularities, occluders)
  // Levenberg damping: JᵀJ + damping · trace(JᵀJ)/6 · I.
  float damping = 1e-5f;
  // A level stops early (on the device) once |ξ| falls below this.
  float convergence_eps = 1e-7f;
  // Tracking-failure thresholds (see the header comment).
  int min_inliers = 300;
  double min_eigenvalue_ratio = 1e-4;
  double scene_scale_m = 1.0;  // translation unit for the conditioning check
  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct AlignRigidLevelReport {
  int iterations = 0;           // solves applied on this level
  double icp_rms_m = 0;         // RMS point-to-plane residual of the last evaluated iteration
  int icp_inliers = 0;
  double photometric_rms = 0;   // RMS intensity residual (unweighted) of the last evaluated iteration
  int photometric_samples = 0;
  bool solve_refused = false;   // the device refused a step (too few samples or not positive definite)
};

struct AlignRigidReport {
  TrackingState state = TrackingState::kLost;
  std::array<AlignRigidLevelReport, fusion::kPyramidLevels> levels;  // index 0 = finest
  double eigenvalue_ratio = 0;   // λ_min/λ_max of the finest level's scaled JᵀJ
  std::string message;           // why tracking was lost; empty when kOk
};

// Tracks the live frame `live` (one DeviceView's pyramid) against `model` (RaycastMaps pyramid,
// rendered at model[0].world_T_camera with the live camera's intrinsics, e.g. BuildRaycastPyramid).
// *world_T_camera: in, the initial estimate (usually the model's pose); out, the estimate, or
// unchanged when tracking is lost. Reads back only the final pose and the per-level statistics.
// Errors (Status): kInvalidArgument (options, null pointers, level sizes or intrinsics that differ
// between live and model, a non-rigid pose), kNotFound (kernels missing: the registry must hold
// solver::EmbeddedKernels()), kDeviceError. Lost tracking is not an error: it is report->state.
[[nodiscard]] Status AlignRigid(cl::ProgramRegistry& registry,
                                const std::array<fusion::ViewLevel, fusion::kPyramidLevels>& live,
                                const std::array<fusion::RaycastMaps, fusion::kPyramidLevels>& model,
                                const AlignRigidOptions& options, Transform* world_T_camera,
                                AlignRigidReport* report);

// The device-reduced normal equations of one level at a given pose (what one iteration of
// AlignRigid assembles), for tests and diagnostics. jtj is full (symmetric); jtr = Jᵀr.
struct RigidNormalEquations {
  Eigen::Matrix<double, 6, 6> jtj = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> jtr = Eigen::Matrix<double, 6, 1>::Zero();
  double icp_sq_sum = 0;
  int icp_inliers = 0;
  double photometric_sq_sum = 0;  // of the weighted residuals λ·r
  int photometric_samples = 0;
};
Result<RigidNormalEquations> ComputeRigidNormalEquations(cl::ProgramRegistry& registry,
                                                         const fusion::ViewLevel& live,
                                                         const fusion::RaycastMaps& model,
                                                         const Transform& reference_T_live, int level,
                                                         const AlignRigidOptions& options);

// One device solve (rigid_solve) of (jtj + damping·trace/6·I) ξ = −jtr, for tests. kInternal when
// the device refuses the system (not positive definite).
Result<Eigen::Matrix<double, 6, 1>> SolveRigidStepOnDevice(cl::ProgramRegistry& registry,
                                                           const Eigen::Matrix<double, 6, 6>& jtj,
                                                           const Eigen::Matrix<double, 6, 1>& jtr, float damping);

}  // namespace holocap::solver
