// AlignRigid: launches of solver/kernels/align_rigid.cl. See solver/align_rigid.h.
#include "solver/align_rigid.h"

#include <fmt/format.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <numbers>
#include <vector>

#include "core/cl/real_buffer.h"
#include "core/cl/cl_status.h"

namespace holocap::solver {
namespace {

constexpr int kNv = 32;          // NV in align_rigid.cl
constexpr int kStatsStride = 48; // ST_STRIDE
constexpr int kStIterations = 32, kStFailed = 33, kStXi = 35;
constexpr int kWorkGroup = 128;  // RIGID_WG
constexpr int kMaxGroups = 128;
constexpr int kMinSamples = 6;

struct RigidParams {
  cl_float distance_gate_m;
  cl_float cos_angle_gate;
  cl_float photometric_weight;
  cl_float photometric_depth_gate_m;
  cl_float photometric_max_residual;
  cl_int level;
  cl_int pad0, pad1;
};
static_assert(sizeof(RigidParams) == 32, "must match RigidParams in align_rigid.cl");

struct Kernels {
  ::cl::Kernel reduce, sum, solve;
  bool fp64 = false;
};

Result<Kernels> GetKernels(cl::ProgramRegistry& registry) {
  Kernels k;
  k.fp64 = registry.context().info().fp64;
  const cl::BuildOptions options;  // defaults, as WarmUp() builds them (RIGID_WG = kWorkGroup)
  HOLOCAP_ASSIGN_OR_RETURN(k.reduce, registry.GetKernel("align_rigid", "rigid_reduce", options));
  HOLOCAP_ASSIGN_OR_RETURN(k.sum, registry.GetKernel("align_rigid", "rigid_sum_partials", options));
  HOLOCAP_ASSIGN_OR_RETURN(k.solve, registry.GetKernel("align_rigid", "rigid_solve", options));
  return k;
}

using cl::RealBuffer;

std::vector<double> PoseRows(const Transform& t) {
  std::vector<double> v(12);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) v[r * 4 + c] = t.matrix()(r, c);
  return v;
}

RigidParams MakeParams(const AlignRigidOptions& o, int level) {
  RigidParams p{};
  p.distance_gate_m = o.distance_gate_m[level];
  p.cos_angle_gate = static_cast<float>(std::cos(o.normal_angle_gate_deg * std::numbers::pi / 180.0));
  p.photometric_weight = o.photometric_weight;
  p.photometric_depth_gate_m = o.photometric_depth_gate_m;
  p.photometric_max_residual = o.photometric_max_residual;
  p.level = level;
  return p;
}

// The device state of one AlignRigid call.
struct State {
  RealBuffer master;   // 12 reals: reference_T_live, row-major 3×4
  cl::Buffer<cl_float> pose;     // the same in float, read by rigid_reduce
  cl::Buffer<cl_int> flags;      // per level: 0 running, 1 converged, 2 refused
  cl::Buffer<cl_float> partials; // kMaxGroups × kNv
  RealBuffer sums;               // kNv
  RealBuffer stats;              // levels × kStatsStride
};

Result<State> CreateState(const cl::Context& ctx, bool fp64, const Transform& reference_T_live) {
  State s;
  HOLOCAP_ASSIGN_OR_RETURN(s.master, RealBuffer::Create(ctx, 12, fp64));
  HOLOCAP_ASSIGN_OR_RETURN(s.pose, cl::Buffer<cl_float>::Create(ctx, 12));
  HOLOCAP_ASSIGN_OR_RETURN(s.flags, cl::Buffer<cl_int>::Create(ctx, fusion::kPyramidLevels));
  HOLOCAP_ASSIGN_OR_RETURN(s.partials, cl::Buffer<cl_float>::Create(ctx, kMaxGroups * kNv));
  HOLOCAP_ASSIGN_OR_RETURN(s.sums, RealBuffer::Create(ctx, kNv, fp64));
  HOLOCAP_ASSIGN_OR_RETURN(s.stats, RealBuffer::Create(ctx, fusion::kPyramidLevels * kStatsStride, fp64));
  const std::vector<double> rows = PoseRows(reference_T_live);
  HOLOCAP_RETURN_IF_ERROR(s.master.Write(ctx, rows));
  const std::vector<float> rows_f(rows.begin(), rows.end());
  HOLOCAP_RETURN_IF_ERROR(s.pose.Write(ctx, rows_f));
  HOLOCAP_RETURN_IF_ERROR(s.flags.Fill(ctx, 0));
  HOLOCAP_RETURN_IF_ERROR(s.stats.Write(ctx, std::vector<double>(fusion::kPyramidLevels * kStatsStride, 0.0)));
  return s;
}

int GroupsFor(int pixels) { return std::clamp((pixels + kWorkGroup - 1) / kWorkGroup, 1, kMaxGroups); }

// rigid_reduce + rigid_sum_partials for one level.
Status EnqueueReduce(const cl::Context& ctx, Kernels& k, const fusion::ViewLevel& live,
                     const fusion::RaycastMaps& model, const State& s, const RigidParams& params) {
  const int groups = GroupsFor(live.width * live.height);
  int a = 0;
  ::cl::Kernel& r = k.reduce;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, live.vertex.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, live.normal.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, live.depth_m.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, live.intensity.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, live.gradient.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, live.camera_buffer.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, model.vertex.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, model.normal.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, model.intensity.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, model.camera_buffer.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, s.pose.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, s.flags.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, sizeof(RigidParams), &params)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, ::cl::Local(sizeof(cl_float) * kNv * kWorkGroup))));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(r.setArg(a++, s.partials.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(
      r, ::cl::NullRange, ::cl::NDRange(static_cast<size_t>(groups) * kWorkGroup), ::cl::NDRange(kWorkGroup))));
  ::cl::Kernel& sum = k.sum;
  a = 0;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sum.setArg(a++, s.partials.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sum.setArg(a++, static_cast<cl_int>(groups))));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sum.setArg(a++, s.flags.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sum.setArg(a++, static_cast<cl_int>(params.level))));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sum.setArg(a++, s.sums.buffer.get())));
  return HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(sum, ::cl::NullRange, ::cl::NDRange(kNv), ::cl::NDRange(kNv)));
}

Status EnqueueSolve(const cl::Context& ctx, Kernels& k, const State& s, int level, const AlignRigidOptions& o) {
  ::cl::Kernel& sv = k.solve;
  int a = 0;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, s.sums.buffer.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, s.master.buffer.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, s.pose.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, s.flags.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, static_cast<cl_int>(level))));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, o.damping)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, o.convergence_eps)));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, static_cast<cl_int>(kMinSamples))));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(sv.setArg(a++, s.stats.buffer.get())));
  return HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(sv, ::cl::NullRange, ::cl::NDRange(1), ::cl::NDRange(1)));
}

void Unpack(const double* v, RigidNormalEquations* ne) {
  int k = 0;
  for (int r = 0; r < 6; ++r)
    for (int c = r; c < 6; ++c) {
      ne->jtj(r, c) = ne->jtj(c, r) = v[k++];
    }
  for (int r = 0; r < 6; ++r) ne->jtr(r) = v[21 + r];
  ne->icp_sq_sum = v[27];
  ne->icp_inliers = static_cast<int>(v[28]);
  ne->photometric_sq_sum = v[29];
  ne->photometric_samples = static_cast<int>(v[30]);
}

Status CheckLevel(const fusion::ViewLevel& live, const fusion::RaycastMaps& model, int l) {
  const size_t n = static_cast<size_t>(live.width) * live.height;
  if (live.width <= 0 || live.height <= 0 || live.vertex.count() < n || live.normal.count() < n ||
      live.depth_m.count() < n || live.intensity.count() < n || live.gradient.count() < 2 * n ||
      live.camera_buffer.count() < 1)
    return InvalidArgumentError(fmt::format("AlignRigid: live level {} is empty or incomplete; build it with BuildViews", l));
  if (model.width != live.width || model.height != live.height || model.vertex.count() < n ||
      model.normal.count() < n || model.intensity.count() < n || model.camera_buffer.count() < 1)
    return InvalidArgumentError(fmt::format(
        "AlignRigid: model level {} is {}x{} but the live level is {}x{}; raycast with the live camera and "
        "BuildRaycastPyramid", l, model.width, model.height, live.width, live.height));
  const cl::CameraParams& a = live.camera;
  const cl::CameraParams& b = model.camera;
  if (std::abs(a.fx - b.fx) > 1e-3f * a.fx || std::abs(a.fy - b.fy) > 1e-3f * a.fy || std::abs(a.cx - b.cx) > 1e-2f ||
      std::abs(a.cy - b.cy) > 1e-2f)
    return InvalidArgumentError(fmt::format("AlignRigid: level {} intrinsics differ between live (fx {} cx {}) and "
                                            "model (fx {} cx {})", l, a.fx, a.cx, b.fx, b.cx));
  return OkStatus();
}

}  // namespace

Status AlignRigidOptions::Validate() const {
  for (int l = 0; l < fusion::kPyramidLevels; ++l) {
    if (iterations[l] < 0 || iterations[l] > 1000)
      return InvalidArgumentError(fmt::format("AlignRigidOptions.iterations[{}] = {}: must be in [0, 1000]", l, iterations[l]));
    if (!std::isfinite(distance_gate_m[l]) || !(distance_gate_m[l] > 0))
      return InvalidArgumentError(fmt::format("AlignRigidOptions.distance_gate_m[{}] = {}: must be a positive length in metres",
                                              l, distance_gate_m[l]));
  }
  if (!(normal_angle_gate_deg > 0 && normal_angle_gate_deg <= 180))
    return InvalidArgumentError(fmt::format("AlignRigidOptions.normal_angle_gate_deg = {}: must be in (0, 180]",
                                            normal_angle_gate_deg));
  if (!std::isfinite(photometric_weight) || photometric_weight < 0)
    return InvalidArgumentError(fmt::format("AlignRigidOptions.photometric_weight = {}: must be >= 0 (0 disables the term)",
                                            photometric_weight));
  if (!(photometric_depth_gate_m > 0) || !(photometric_max_residual > 0))
    return InvalidArgumentError("AlignRigidOptions.photometric_depth_gate_m and photometric_max_residual must be positive");
  if (!std::isfinite(damping) || damping < 0)
    return InvalidArgumentError(fmt::format("AlignRigidOptions.damping = {}: must be >= 0", damping));
  if (!std::isfinite(convergence_eps) || convergence_eps < 0)
    return InvalidArgumentError("AlignRigidOptions.convergence_eps must be >= 0");
  if (min_inliers < kMinSamples)
    return InvalidArgumentError(fmt::format("AlignRigidOptions.min_inliers = {}: must be at least 6", min_inliers));
  if (!(min_eigenvalue_ratio >= 0 && min_eigenvalue_ratio < 1))
    return InvalidArgumentError("AlignRigidOptions.min_eigenvalue_ratio must be in [0, 1)");
  if (!(scene_scale_m > 0) || !std::isfinite(scene_scale_m))
    return InvalidArgumentError("AlignRigidOptions.scene_scale_m must be a positive length in metres");
  return OkStatus();
}

Status AlignRigid(cl::ProgramRegistry& registry, const std::array<fusion::ViewLevel, fusion::kPyramidLevels>& live,
                  const std::array<fusion::RaycastMaps, fusion::kPyramidLevels>& model,
                  const AlignRigidOptions& options, Transform* world_T_camera, AlignRigidReport* report) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (world_T_camera == nullptr || report == nullptr)
    return InvalidArgumentError("AlignRigid: world_T_camera and report must not be null");
  if (!world_T_camera->matrix().allFinite() || !IsRigid(world_T_camera->matrix(), 1e-4) ||
      !IsRigid(model[0].world_T_camera.matrix(), 1e-4))
    return InvalidArgumentError("AlignRigid: the initial or the model pose is not a finite rigid transform");
  for (int l = 0; l < fusion::kPyramidLevels; ++l) HOLOCAP_RETURN_IF_ERROR(CheckLevel(live[l], model[l], l));
  *report = AlignRigidReport{};
  const cl::Context& ctx = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(Kernels k, GetKernels(registry));
  const Transform world_T_reference = model[0].world_T_camera;
  const Transform reference_T_live = world_T_reference.inverse() * *world_T_camera;
  HOLOCAP_ASSIGN_OR_RETURN(State s, CreateState(ctx, k.fp64, reference_T_live));

  // Every iteration of every level is enqueued without a host wait.
  for (int l = fusion::kPyramidLevels - 1; l >= 0; --l) {
    const RigidParams params = MakeParams(options, l);
    for (int it = 0; it < options.iterations[l]; ++it) {
      HOLOCAP_RETURN_IF_ERROR(EnqueueReduce(ctx, k, live[l], model[l], s, params));
      HOLOCAP_RETURN_IF_ERROR(EnqueueSolve(ctx, k, s, l, options));
    }
  }
  // The only read-backs: the pose and the per-level records.
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> pose, s.master.Read(ctx, 12));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> stats, s.stats.Read(ctx, fusion::kPyramidLevels * kStatsStride));

  RigidNormalEquations finest;
  for (int l = 0; l < fusion::kPyramidLevels; ++l) {
    const double* st = stats.data() + l * kStatsStride;
    RigidNormalEquations ne;
    Unpack(st, &ne);
    AlignRigidLevelReport& lr = report->levels[l];
    lr.iterations = static_cast<int>(st[kStIterations]);
    lr.solve_refused = st[kStFailed] != 0;
    lr.icp_inliers = ne.icp_inliers;
    lr.icp_rms_m = ne.icp_inliers ? std::sqrt(ne.icp_sq_sum / ne.icp_inliers) : 0.0;
    lr.photometric_samples = ne.photometric_samples;
    lr.photometric_rms = ne.photometric_samples && options.photometric_weight > 0
                             ? std::sqrt(ne.photometric_sq_sum / ne.photometric_samples) / options.photometric_weight
                             : 0.0;
    if (l == 0) finest = ne;
  }
  Transform estimate = Transform::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) estimate.matrix()(r, c) = pose[r * 4 + c];
  // Conditioning of the finest level's final JᵀJ, translation in units of scene_scale_m.
  Eigen::Matrix<double, 6, 1> scale;
  scale << 1, 1, 1, options.scene_scale_m, options.scene_scale_m, options.scene_scale_m;
  const Eigen::Matrix<double, 6, 6> scaled = scale.asDiagonal() * finest.jtj * scale.asDiagonal();
  if (scaled.allFinite() && scaled.trace() > 0) {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig(scaled, Eigen::EigenvaluesOnly);
    report->eigenvalue_ratio = std::max(0.0, eig.eigenvalues()(0)) / eig.eigenvalues()(5);
  }
  const AlignRigidLevelReport& f = report->levels[0];
  if (f.icp_inliers < options.min_inliers) {
    report->message = fmt::format("{} ICP inliers at the finest level, fewer than min_inliers = {}", f.icp_inliers,
                                  options.min_inliers);
  } else if (!(report->eigenvalue_ratio >= options.min_eigenvalue_ratio)) {
    report->message = fmt::format("ill-conditioned: eigenvalue ratio {:.3g} < min_eigenvalue_ratio {:.3g} "
                                  "(the scene leaves a motion unconstrained)", report->eigenvalue_ratio,
                                  options.min_eigenvalue_ratio);
  } else if (f.solve_refused) {
    report->message = "the device refused a finest-level step (not positive definite)";
  } else if (!estimate.matrix().allFinite() || !IsRigid(estimate.matrix(), 1e-3)) {
    report->message = "the estimated pose is not finite or not rigid";
  }
  if (!report->message.empty()) {
    report->state = TrackingState::kLost;
    return OkStatus();  // *world_T_camera keeps the last good pose
  }
  report->state = TrackingState::kOk;
  *world_T_camera = world_T_reference * estimate;
  return OkStatus();
}

Result<RigidNormalEquations> ComputeRigidNormalEquations(cl::ProgramRegistry& registry, const fusion::ViewLevel& live,
                                                         const fusion::RaycastMaps& model,
                                                         const Transform& reference_T_live, int level,
                                                         const AlignRigidOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (level < 0 || level >= fusion::kPyramidLevels)
    return InvalidArgumentError(fmt::format("ComputeRigidNormalEquations: level {} out of range", level));
  HOLOCAP_RETURN_IF_ERROR(CheckLevel(live, model, level));
  const cl::Context& ctx = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(Kernels k, GetKernels(registry));
  HOLOCAP_ASSIGN_OR_RETURN(State s, CreateState(ctx, k.fp64, reference_T_live));
  HOLOCAP_RETURN_IF_ERROR(EnqueueReduce(ctx, k, live, model, s, MakeParams(options, level)));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> sums, s.sums.Read(ctx, kNv));
  RigidNormalEquations ne;
  Unpack(sums.data(), &ne);
  return ne;
}

Result<Eigen::Matrix<double, 6, 1>> SolveRigidStepOnDevice(cl::ProgramRegistry& registry,
                                                           const Eigen::Matrix<double, 6, 6>& jtj,
                                                           const Eigen::Matrix<double, 6, 1>& jtr, float damping) {
  const cl::Context& ctx = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(Kernels k, GetKernels(registry));
  HOLOCAP_ASSIGN_OR_RETURN(State s, CreateState(ctx, k.fp64, Transform::Identity()));
  std::vector<double> sums(kNv, 0.0);
  int i = 0;
  for (int r = 0; r < 6; ++r)
    for (int c = r; c < 6; ++c) sums[i++] = jtj(r, c);
  for (int r = 0; r < 6; ++r) sums[21 + r] = jtr(r);
  sums[28] = 1000;  // sample count: enough for the solve to run
  HOLOCAP_RETURN_IF_ERROR(s.sums.Write(ctx, sums));
  AlignRigidOptions o;
  o.damping = damping;
  o.convergence_eps = 0;
  HOLOCAP_RETURN_IF_ERROR(EnqueueSolve(ctx, k, s, 0, o));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> stats, s.stats.Read(ctx, kStatsStride));
  if (stats[kStFailed] != 0) return InternalError("SolveRigidStepOnDevice: the device refused the system");
  Eigen::Matrix<double, 6, 1> xi;
  for (int r = 0; r < 6; ++r) xi(r) = stats[kStXi + r];
  return xi;
}

}  // namespace holocap::solver
