// The device backend of AlignNonRigid (solver/kernels/non_rigid_device.cl). See
// solver/align_non_rigid.h for the contract and solver/non_rigid_problem.h for the maths.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/cl/program_registry.h"
#include "fusion/device_views.h"
#include "fusion/warp_field.h"
#include "solver/block_sparse_structure.h"
#include "solver/non_rigid_options.h"
#include "solver/non_rigid_problem.h"

namespace holocap::solver {

// The LM loop on the device. `problem` supplies the graph, key surface, correspondences, edge
// weights and options (its host views are not used: `views` are read on the device).
[[nodiscard]] Status SolveNonRigidOnDevice(cl::ProgramRegistry& registry, const NonRigidProblem& problem,
                                           const BlockSparseStructure& structure, const fusion::DeviceViews& views,
                                           fusion::WarpField* warp, SolveReport* report);

// One device evaluation and assembly at `warp`, read back: for tests against the host reference.
struct DeviceNormalEquations {
  std::vector<Matrix6d> jtj;  // upper blocks in structure order
  Eigen::VectorXd jtr;
  TermEnergies energy;
};
[[nodiscard]] Result<DeviceNormalEquations> AssembleNormalEquationsOnDevice(
    cl::ProgramRegistry& registry, const NonRigidProblem& problem, const BlockSparseStructure& structure,
    const fusion::DeviceViews& views, const fusion::WarpField& warp);

// The device block-Jacobi PCG on (H + μD) x = −g with H, g given (H upper blocks in structure
// order, D the mean diagonal of §6), `iterations` iterations from x = 0: for tests against CHOLMOD.
[[nodiscard]] Result<Eigen::VectorXd> SolvePcgOnDevice(cl::ProgramRegistry& registry,
                                                       const BlockSparseStructure& structure,
                                                       const std::vector<Matrix6d>& jtj, const Eigen::VectorXd& jtr,
                                                       double mu, int iterations);

}  // namespace holocap::solver
