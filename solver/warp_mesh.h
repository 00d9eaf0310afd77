// WarpMesh: the embedded-deformation warp of mesh vertices and normals on the OpenCL device
// (solver/kernels/warp_mesh.cl), algorithm.md §4 and fusion/warp_field.h:
//   ṽ = G · Σ_k w_k [R_k (v − g_k) + g_k + t_k],   ñ = normalize(G.R · Σ_k w_k R_k n).
// The kernel reads plain buffers (DeviceGraph, DeviceWarpField); the non-rigid solver can launch
// it on node transforms it keeps on the device, and on any skinned point set (WarpPoints).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh warped, solver::WarpMesh(registry, key_mesh, graph, warp));
// or, with everything on the device:
//   HOLOCAP_ASSIGN_OR_RETURN(auto dg, solver::DeviceGraph::Upload(ctx, graph));
//   HOLOCAP_ASSIGN_OR_RETURN(auto dw, solver::DeviceWarpField::Upload(ctx, warp));
//   HOLOCAP_RETURN_IF_ERROR(solver::WarpMesh(registry, dg, dw, vertices, &normals, &out_vertices, &out_normals));
#pragma once

#include "core/cl/buffer.h"
#include "core/cl/program_registry.h"
#include "core/mesh.h"
#include "fusion/deformation_graph.h"
#include "fusion/warp_field.h"
#include "solver/device_graph.h"
#include "solver/device_warp_field.h"

namespace holocap::solver {

// Enqueues warp_mesh over `num_points` points skinned by `skin_nodes` / `skin_weights`, reading
// node positions from `node_positions` and transforms from `warp`. `normals` and `warped_normals`
// may both be null (points only). Enqueue only: no host transfer, no Finish. Buffers hold at least
// num_points elements. Errors: kInvalidArgument (sizes, null outputs, num_points < 1), kNotFound
// (registry lacks solver::EmbeddedKernels()), kDeviceError.
[[nodiscard]] Status WarpPoints(cl::ProgramRegistry& registry, const cl::Buffer<cl::Float4>& node_positions,
                                const DeviceWarpField& warp, const cl::Buffer<cl_int4>& skin_nodes,
                                const cl::Buffer<cl::Float4>& skin_weights, const cl::Buffer<cl::Float4>& points,
                                const cl::Buffer<cl::Float4>* normals, int num_points,
                                cl::Buffer<cl::Float4>* warped_points, cl::Buffer<cl::Float4>* warped_normals);

// The graph's own vertices: WarpPoints with graph.vertex_nodes / vertex_weights and
// graph.num_vertices points. Enqueue only.
[[nodiscard]] Status WarpMesh(cl::ProgramRegistry& registry, const DeviceGraph& graph, const DeviceWarpField& warp,
                              const cl::Buffer<cl::Float4>& vertices, const cl::Buffer<cl::Float4>* normals,
                              cl::Buffer<cl::Float4>* warped_vertices, cl::Buffer<cl::Float4>* warped_normals);

// Host convenience: uploads `key_mesh` (skinned by `graph`, built from it), `graph` and `warp`,
// warps on the device and returns the warped mesh (same triangles and colours; normals warped
// when the mesh has them). Errors as above, plus kInvalidArgument when the graph's vertex count
// or the warp's node count does not match.
[[nodiscard]] Result<TriangleMesh> WarpMesh(cl::ProgramRegistry& registry, const TriangleMesh& key_mesh,
                                            const fusion::DeformationGraph& graph, const fusion::WarpField& warp);

}  // namespace holocap::solver
