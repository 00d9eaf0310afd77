// AlignNonRigid: the multi-view non-rigid Levenberg–Marquardt solve of the embedded-deformation
// graph (algorithm.md §4–§6). Warps the key surface onto the data views (and the correspondence
// targets) by per-node rotations and translations; the global rigid part (warp->global, solved
// first by rigid ICP) is held fixed. The energy, weights and gates are documented in
// solver/non_rigid_options.h, the Jacobians and conventions in solver/non_rigid_problem.h.
//
// Backends (NonRigidOptions::backend):
//   kDevicePcg   the whole LM loop on the OpenCL device (solver/non_rigid_device.h): association,
//                bucketed block JᵀJ/Jᵀr, block-Jacobi PCG, step, re-evaluation and the
//                accept/reject/μ update; nothing is read back until the loop ends.
//   kHostCholmod the same energy on the host in double (solver/non_rigid_problem.h) with CHOLMOD
//                (solver/sparse_cholesky.h); the views' data level is downloaded once per call.
//
// AlignNonRigid is one frame of solver/non_rigid_solver.h's NonRigidSolver (created and released
// per call); trackers that solve every frame against the same key mesh keep a NonRigidSolver, which
// uploads the key surface, graph and assembly buckets once.
//
// Failed solves are reports, not errors: empty input (no vertices, no nodes, no views), a graph
// of fewer than 2 nodes (a rigid problem: use AlignRigid), no data residual and no correspondence
// at the start warp (no foreground pixels, all-invalid or NaN depth), a non-finite cost or step,
// or a fatal linear-solver status give report->converged = false and report->failure, and leave
// *warp as passed in. Otherwise *warp receives the last accepted estimate (also when the iteration
// cap stops the solve: termination kMaxIterations).
//
// Example usage:
//   fusion::WarpField warp = fusion::WarpField::Identity(graph.num_nodes());
//   warp.global = data_T_key;                        // from rigid ICP
//   solver::SolveReport report;
//   HOLOCAP_RETURN_IF_ERROR(solver::AlignNonRigid(registry, mesh.vertices, mesh.normals, graph, views,
//                                                 {}, {}, &warp, &report));
//   if (!report.converged && !report.failure.empty()) { /* keep the previous warp */ }
#pragma once

#include <Eigen/Core>
#include <span>

#include "core/cl/program_registry.h"
#include "fusion/deformation_graph.h"
#include "fusion/device_views.h"
#include "fusion/warp_field.h"
#include "solver/block_sparse_structure.h"
#include "solver/correspondences.h"
#include "solver/non_rigid_options.h"
#include "solver/non_rigid_problem.h"

namespace holocap::solver {

// key_vertices/key_normals: #V key-model-space positions (metres) and unit normals, the vertices
// `graph` skins. views: every view's level options.data_level is used. *warp: in, the start
// (#N nodes; usually the previous frame's result or WarpField::Identity, with global set); out,
// the estimate. Errors (Status): kInvalidArgument (options; null pointers; #V differing between
// vertices, normals and graph; a non-finite vertex; a warp whose node count differs from the
// graph's or is not finite; a correspondence naming a vertex outside [0, #V) or a non-finite
// target; an incomplete view level), kNotFound (kernels missing: the registry must hold
// solver::EmbeddedKernels()), kDeviceError.
[[nodiscard]] Status AlignNonRigid(cl::ProgramRegistry& registry, std::span<const Eigen::Vector3f> key_vertices,
                                   std::span<const Eigen::Vector3f> key_normals, const fusion::DeformationGraph& graph,
                                   const fusion::DeviceViews& views, const Correspondences& correspondences,
                                   const NonRigidOptions& options, fusion::WarpField* warp, SolveReport* report);

// The host LM loop on a prepared problem (problem.edge_weights filled for `structure`), CHOLMOD
// for the steps. What kHostCholmod runs after downloading the views; also usable without a device.
// Same report semantics as AlignNonRigid; Status errors only for inconsistent inputs.
[[nodiscard]] Status SolveNonRigidOnHost(const NonRigidProblem& problem, const BlockSparseStructure& structure,
                                         fusion::WarpField* warp, SolveReport* report);
// The same with a fixed data term when `fixed_data` is not null: those pairs at every evaluation
// instead of AssociateData (problem.views unused). See solver/non_rigid_solver.h.
[[nodiscard]] Status SolveNonRigidOnHost(const NonRigidProblem& problem, const BlockSparseStructure& structure,
                                         const std::vector<DataPair>* fixed_data, fusion::WarpField* warp,
                                         SolveReport* report);

// Downloads level `level` of every view (vertex and normal maps; with `with_color` the intensity
// and its gradient, with `with_silhouette` the silhouette) into host views.
[[nodiscard]] Result<std::vector<HostView>> DownloadViews(const cl::Context& context, const fusion::DeviceViews& views,
                                                          int level,
                                                          bool with_color = false, bool with_silhouette = false);

}  // namespace holocap::solver
