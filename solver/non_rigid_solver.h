// NonRigidSolver: the non-rigid solve of solver/align_non_rigid.h as an object made once per key
// mesh and graph and reused for every frame. Create() checks and copies the key surface and graph,
// builds the block structure and its assembly buckets (solver/block_sparse_structure.h) and — for
// the device backend, on first use — uploads them with every work buffer (solver/non_rigid_device.h),
// so that a per-frame Solve() uploads only the start warp, edge weights, correspondences and view
// poses. AlignNonRigid is Create() + Solve() in one call.
//
// Two data-association modes:
//   Solve()          re-associates projectively at every evaluation (§5.1), the tracking mode;
//   SolveFixedData() keeps the data pairs it is given (e.g. Associate() at the start warp) for the
//                    whole LM run: one fixed least-squares energy, what an outer association loop
//                    or an external solver (the Ceres comparison in
//                    tests/benchmarks/solver_nonrigid_benchmark.cc) minimises.
// Both backends (options.backend) implement both modes.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<solver::NonRigidSolver> solver,
//                            solver::NonRigidSolver::Create(registry, key.vertices, key.normals, graph));
//   for (const fusion::DeviceViews& views : frames) {
//     HOLOCAP_RETURN_IF_ERROR(solver->Solve(views, correspondences, options, &warp, &report));
//   }
#pragma once

#include <Eigen/Core>
#include <memory>
#include <span>
#include <vector>

#include "core/cl/program_registry.h"
#include "fusion/deformation_graph.h"
#include "fusion/device_views.h"
#include "fusion/warp_field.h"
#include "solver/block_sparse_structure.h"
#include "solver/correspondences.h"
#include "solver/non_rigid_device.h"
#include "solver/non_rigid_options.h"
#include "solver/non_rigid_problem.h"

namespace holocap::solver {

class NonRigidSolver {
 public:
  // key_vertices/key_normals: #V key-model-space positions (metres) and unit normals, the vertices
  // `graph` skins (copied). The registry must hold solver::EmbeddedKernels() and outlive the
  // solver. Errors: kInvalidArgument (no vertices, no nodes, #V differing between vertices,
  // normals and graph, a non-finite vertex or normal, an inconsistent graph).
  // key_intensity: empty, or #V luminances in [0, 1] (0: none) for E_color (NonRigidOptions::color_weight).
  [[nodiscard]] static Result<std::unique_ptr<NonRigidSolver>> Create(cl::ProgramRegistry& registry,
                                                                      std::span<const Eigen::Vector3f> key_vertices,
                                                                      std::span<const Eigen::Vector3f> key_normals,
                                                                      const fusion::DeformationGraph& graph,
                                                                      std::span<const float> key_intensity = {});

  // One frame: the contract, errors and report semantics of AlignNonRigid. With
  // options.hull_weight > 0, E_hull reads `hull` when given (BuildHullFields of these views, once
  // per frame set for all its solves); otherwise this call builds the images itself.
  [[nodiscard]] Status Solve(const fusion::DeviceViews& views, const Correspondences& correspondences,
                             const NonRigidOptions& options, fusion::WarpField* warp, SolveReport* report,
                             const DeviceHullFields* hull = nullptr);
  // E_hull's images of `views` at options.data_level and options.hull_radius_px (device backend;
  // the host backend builds its own from the downloaded views).
  [[nodiscard]] Status BuildHullFields(const fusion::DeviceViews& views, const NonRigidOptions& options,
                                       DeviceHullFields* fields);

  // One frame with a fixed data term: `pairs` (world-frame points and data normals; vertex in
  // [0, #V), finite) at every evaluation, no projective search, no views. Same report semantics
  // (no pair and no correspondence: kNotRun). Errors as Solve, plus a pair out of range.
  [[nodiscard]] Status SolveFixedData(const std::vector<DataPair>& pairs, const Correspondences& correspondences,
                                      const NonRigidOptions& options, fusion::WarpField* warp, SolveReport* report);

  // The §5.1 association at `warp` on the host (AssociateData: the same pairs the device picks),
  // with options.data_level of `views` downloaded. Errors: kInvalidArgument (warp, views), kDeviceError.
  [[nodiscard]] Result<std::vector<DataPair>> Associate(const fusion::DeviceViews& views,
                                                        const NonRigidOptions& options, const fusion::WarpField& warp);

  NonRigidSolver(const NonRigidSolver&) = delete;
  NonRigidSolver& operator=(const NonRigidSolver&) = delete;

  const fusion::DeformationGraph& graph() const { return graph_; }
  const BlockSparseStructure& structure() const { return structure_; }
  // The key surface, graph and — after a Solve — that frame's edge weights, correspondences and
  // options (the host form of the last problem solved).
  const NonRigidProblem& problem() const { return problem_; }

 private:
  NonRigidSolver(cl::ProgramRegistry& registry, fusion::DeformationGraph graph);
  Status CheckFrame(const fusion::DeviceViews* views, const Correspondences& correspondences,
                    const NonRigidOptions& options, const fusion::WarpField& warp) const;
  Status Run(const fusion::DeviceViews* views, const std::vector<DataPair>* pairs,
             const Correspondences& correspondences, const NonRigidOptions& options, fusion::WarpField* warp,
             SolveReport* report, const DeviceHullFields* hull);

  cl::ProgramRegistry* registry_;
  fusion::DeformationGraph graph_;
  BlockSparseStructure structure_;
  NonRigidProblem problem_;                 // problem_.graph points at graph_
  std::unique_ptr<NonRigidDevice> device_;  // created on the first device solve
  DeviceHullFields own_hull_;               // built by a Solve that was given no hull images
};

}  // namespace holocap::solver
