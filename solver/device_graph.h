// DeviceGraph: the device copy of a fusion::DeformationGraph that the device warps and the
// non-rigid solver read (algorithm.md §3). Plain cl buffers in the layouts of
// solver/kernels/warp_mesh.cl, so kernels take them directly.
//
// Shapes (libigl style):
//   node_positions   #N  float4 (g_k, w = 0)
//   node_normals     #N  float4 (unit normal, w = 0)
//   edge_offsets     #N+1 int, edge_targets #E int (CSR of the node graph; #E ≥ 1: a graph without
//                    edges holds one unused entry, since OpenCL has no zero-sized buffers)
//   vertex_nodes     #V  int4 skinning node ids (−1 = unused slot)
//   vertex_weights   #V  float4 matching weights
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(solver::DeviceGraph device_graph, solver::DeviceGraph::Upload(ctx, graph));
#pragma once

#include "core/cl/buffer.h"
#include "core/cl/context.h"
#include "core/cl/depth_to_vertex.h"  // cl::Float4
#include "fusion/deformation_graph.h"

namespace holocap::solver {

struct DeviceGraph {
  int num_nodes = 0;
  int num_vertices = 0;
  int num_edges = 0;  // entries of edge_targets in use
  cl::Buffer<cl::Float4> node_positions;
  cl::Buffer<cl::Float4> node_normals;
  cl::Buffer<cl_int> edge_offsets;
  cl::Buffer<cl_int> edge_targets;
  cl::Buffer<cl_int4> vertex_nodes;
  cl::Buffer<cl::Float4> vertex_weights;

  // Allocates and fills every buffer (blocking writes). Errors: kInvalidArgument for a graph
  // without nodes or vertices or with inconsistent array sizes, kDeviceError from OpenCL.
  [[nodiscard]] static Result<DeviceGraph> Upload(const cl::Context& ctx, const fusion::DeformationGraph& graph);
};

}  // namespace holocap::solver
