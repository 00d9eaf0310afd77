// NonRigidDevice: the device backend of the non-rigid solve (solver/kernels/non_rigid_device.cl),
// kept across frames. See solver/align_non_rigid.h for the contract and solver/non_rigid_problem.h
// for the maths.
//
// Create() uploads what belongs to one key surface and graph — key vertices and normals, skinning,
// node positions, directed edges, the block structure with its assembly buckets — and creates every
// work buffer (node states, per-vertex metrics, JᵀJ, PCG vectors, LM state). Each Solve() then
// uploads only the per-frame inputs: the start warp and global transform, the ARAP edge weights,
// the correspondences, the per-view poses (or the fixed data pairs) and the scalar parameters, a
// few kilobytes plus #V+1 correspondence offsets. Buffers sized by the options (PCG scalars,
// per-iteration records) or by the views (z-buffers) grow when a call needs more.
//
// Data association. With `fixed_data` null the data term re-associates projectively at every
// evaluation (§5.1, the z-buffer and gates of solver/non_rigid_problem.h's AssociateData, on the
// device). With `fixed_data` given, those (vertex, view, point, normal) pairs are the data term of
// every evaluation (nr_data_fixed; the views are not read): the LM then minimises one fixed
// least-squares energy, the form an outer association loop or an external solver (the Ceres
// comparison in tests/benchmarks/solver_nonrigid_benchmark.cc) uses.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<NonRigidDevice> device,
//                            NonRigidDevice::Create(registry, problem, structure));   // once per key mesh
//   for (each frame) HOLOCAP_RETURN_IF_ERROR(device->Solve(frame_problem, &views, nullptr, &warp, &report));
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "core/cl/program_registry.h"
#include "fusion/device_views.h"
#include "fusion/warp_field.h"
#include "solver/block_sparse_structure.h"
#include "solver/non_rigid_options.h"
#include "solver/non_rigid_problem.h"

namespace holocap::solver {

// One device evaluation and assembly at `warp`, read back: for tests against the host reference.
struct DeviceNormalEquations {
  std::vector<Matrix6d> jtj;  // upper blocks in structure order
  Eigen::VectorXd jtr;
  TermEnergies energy;
};

// E_hull's images of one frame set on the device (the hull_* kernels; host twin ComputeHullFields in
// solver/non_rigid_problem.h), built once and read by every solve of that frame set.
struct DeviceHullFields {
  int num_views = 0;
  cl::Buffer<cl_float2> texels;                // (S, depth) per pixel, the views one after another
  cl::Buffer<cl_int4> info;                    // per view: texel offset, width, height, 0
  cl::Buffer<cl::CameraParams> cameras;        // per view, at the level built
  cl::Buffer<cl_float> depth_T_world;          // per view, 12 floats (row-major 3×4)
  cl::Buffer<cl_int> scratch_a, scratch_b;     // the filter's ping-pong images (largest view)
  cl::Buffer<cl_float> depth_a, depth_b;       // the carving depth's
};

// Builds `fields` from level `level` of every view (enqueued; no host wait). radius_px in [1, 7].
// The registry must hold solver::EmbeddedKernels(). Errors: kInvalidArgument, kNotFound, kDeviceError.
[[nodiscard]] Status BuildDeviceHullFields(cl::ProgramRegistry& registry, const fusion::DeviceViews& views, int level,
                                           int radius_px, DeviceHullFields* fields);

class NonRigidDevice {
 public:
  // `problem` supplies the graph and the key surface (its correspondences, views, edge weights and
  // options are per solve). The registry must hold solver::EmbeddedKernels() and outlive the object.
  // Errors: kInvalidArgument (no vertices or nodes, #V differing between problem and graph),
  // kNotFound (kernels), kDeviceError.
  [[nodiscard]] static Result<std::unique_ptr<NonRigidDevice>> Create(cl::ProgramRegistry& registry,
                                                                      const NonRigidProblem& problem,
                                                                      const BlockSparseStructure& structure);
  ~NonRigidDevice();
  NonRigidDevice(const NonRigidDevice&) = delete;
  NonRigidDevice& operator=(const NonRigidDevice&) = delete;

  // The LM loop on the device. `problem` must have the key surface and graph of Create (checked by
  // size) and supplies correspondences, edge weights (problem.edge_weights, structure order) and
  // options; its host views are not used. `views` (level options.data_level) are read unless
  // `fixed_data` is given (then `views` may be null). Report semantics of AlignNonRigid.
  // E_hull runs when options.hull_weight > 0 and `hull` is given (the caller builds it once per
  // frame set with BuildDeviceHullFields; NonRigidSolver does).
  [[nodiscard]] Status Solve(const NonRigidProblem& problem, const fusion::DeviceViews* views,
                             const std::vector<DataPair>* fixed_data, fusion::WarpField* warp, SolveReport* report,
                             const DeviceHullFields* hull = nullptr);

  // One evaluation and assembly at `warp`, read back (tests).
  [[nodiscard]] Result<DeviceNormalEquations> Assemble(const NonRigidProblem& problem, const fusion::DeviceViews* views,
                                                       const std::vector<DataPair>* fixed_data,
                                                       const fusion::WarpField& warp,
                                                       const DeviceHullFields* hull = nullptr);

  struct State;  // the device buffers (non_rigid_device.cc)

 private:
  explicit NonRigidDevice(std::unique_ptr<State> state);
  std::unique_ptr<State> state_;
};

// One-shot wrappers (create, solve, release): the device backend of AlignNonRigid before the
// persistent object existed; kept for callers that solve once.
[[nodiscard]] Status SolveNonRigidOnDevice(cl::ProgramRegistry& registry, const NonRigidProblem& problem,
                                           const BlockSparseStructure& structure, const fusion::DeviceViews& views,
                                           fusion::WarpField* warp, SolveReport* report);
[[nodiscard]] Result<DeviceNormalEquations> AssembleNormalEquationsOnDevice(
    cl::ProgramRegistry& registry, const NonRigidProblem& problem, const BlockSparseStructure& structure,
    const fusion::DeviceViews& views, const fusion::WarpField& warp);

// The device block-Jacobi PCG on (H + μD) x = −g with H, g given (H upper blocks in structure
// order, D the mean diagonal of §6), `iterations` iterations from x = 0: for tests against CHOLMOD.
// `fused`: the single-work-group pcg_fused kernel instead of the 6-launch loop.
[[nodiscard]] Result<Eigen::VectorXd> SolvePcgOnDevice(cl::ProgramRegistry& registry,
                                                       const BlockSparseStructure& structure,
                                                       const std::vector<Matrix6d>& jtj, const Eigen::VectorXd& jtr,
                                                       double mu, int iterations, bool fused = false);

}  // namespace holocap::solver
