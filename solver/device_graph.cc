// DeviceGraph::Upload. See solver/device_graph.h.
#include "solver/device_graph.h"

#include <fmt/format.h>

#include <vector>

namespace holocap::solver {

Result<DeviceGraph> DeviceGraph::Upload(const cl::Context& ctx, const fusion::DeformationGraph& graph) {
  const int n = graph.num_nodes();
  const int v = graph.num_vertices();
  if (n == 0 || v == 0)
    return InvalidArgumentError(fmt::format(
        "DeviceGraph::Upload: the graph has {} nodes and {} skinned vertices; build it with BuildDeformationGraph", n, v));
  if (graph.node_normals.size() != static_cast<size_t>(n) || graph.edge_offsets.size() != static_cast<size_t>(n + 1) ||
      graph.vertex_weights.size() != static_cast<size_t>(v) || graph.edge_offsets.back() < 0 ||
      static_cast<size_t>(graph.edge_offsets.back()) != graph.edge_targets.size())
    return InvalidArgumentError(fmt::format(
        "DeviceGraph::Upload: inconsistent graph arrays ({} positions, {} normals, {} edge offsets, {} edge targets, "
        "{} vertex node rows, {} weight rows)",
        n, graph.node_normals.size(), graph.edge_offsets.size(), graph.edge_targets.size(), v,
        graph.vertex_weights.size()));
  DeviceGraph d;
  d.num_nodes = n;
  d.num_vertices = v;
  d.num_edges = static_cast<int>(graph.edge_targets.size());
  std::vector<cl::Float4> positions(n), normals(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3f& p = graph.node_positions[i];
    const Eigen::Vector3f& q = graph.node_normals[i];
    positions[i] = {p.x(), p.y(), p.z(), 0.0f};
    normals[i] = {q.x(), q.y(), q.z(), 0.0f};
  }
  std::vector<cl_int4> nodes(v);
  std::vector<cl::Float4> weights(v);
  for (int j = 0; j < v; ++j) {
    for (int s = 0; s < 4; ++s) nodes[j].s[s] = graph.vertex_nodes[j][s];
    const auto& w = graph.vertex_weights[j];
    weights[j] = {w[0], w[1], w[2], w[3]};
  }
  static_assert(fusion::kSkinNeighbours == 4, "the int4/float4 skinning layout holds 4 slots");
  std::vector<cl_int> targets(graph.edge_targets.begin(), graph.edge_targets.end());
  if (targets.empty()) targets.push_back(-1);  // no zero-sized buffers
  HOLOCAP_ASSIGN_OR_RETURN(d.node_positions, cl::Buffer<cl::Float4>::Create(ctx, n, CL_MEM_READ_ONLY));
  HOLOCAP_ASSIGN_OR_RETURN(d.node_normals, cl::Buffer<cl::Float4>::Create(ctx, n, CL_MEM_READ_ONLY));
  HOLOCAP_ASSIGN_OR_RETURN(d.edge_offsets, cl::Buffer<cl_int>::Create(ctx, n + 1, CL_MEM_READ_ONLY));
  HOLOCAP_ASSIGN_OR_RETURN(d.edge_targets, cl::Buffer<cl_int>::Create(ctx, targets.size(), CL_MEM_READ_ONLY));
  HOLOCAP_ASSIGN_OR_RETURN(d.vertex_nodes, cl::Buffer<cl_int4>::Create(ctx, v, CL_MEM_READ_ONLY));
  HOLOCAP_ASSIGN_OR_RETURN(d.vertex_weights, cl::Buffer<cl::Float4>::Create(ctx, v, CL_MEM_READ_ONLY));
  HOLOCAP_RETURN_IF_ERROR(d.node_positions.Write(ctx, positions));
  HOLOCAP_RETURN_IF_ERROR(d.node_normals.Write(ctx, normals));
  const std::vector<cl_int> offsets(graph.edge_offsets.begin(), graph.edge_offsets.end());
  HOLOCAP_RETURN_IF_ERROR(d.edge_offsets.Write(ctx, offsets));
  HOLOCAP_RETURN_IF_ERROR(d.edge_targets.Write(ctx, targets));
  HOLOCAP_RETURN_IF_ERROR(d.vertex_nodes.Write(ctx, nodes));
  HOLOCAP_RETURN_IF_ERROR(d.vertex_weights.Write(ctx, weights));
  return d;
}

}  // namespace holocap::solver
