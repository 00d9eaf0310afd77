// WarpPoints / WarpMesh: launches of solver/kernels/warp_mesh.cl. See solver/warp_mesh.h.
#include "solver/warp_mesh.h"

#include <fmt/format.h>

#include <vector>

#include "core/cl/cl_status.h"
#include "core/cl/kernel_args.h"

namespace holocap::solver {

Status WarpPoints(cl::ProgramRegistry& registry, const cl::Buffer<cl::Float4>& node_positions,
                  const DeviceWarpField& warp, const cl::Buffer<cl_int4>& skin_nodes,
                  const cl::Buffer<cl::Float4>& skin_weights, const cl::Buffer<cl::Float4>& points,
                  const cl::Buffer<cl::Float4>* normals, int num_points, cl::Buffer<cl::Float4>* warped_points,
                  cl::Buffer<cl::Float4>* warped_normals) {
  if (num_points < 1) return InvalidArgumentError(fmt::format("WarpPoints: num_points = {} must be ≥ 1", num_points));
  if (warped_points == nullptr) return InvalidArgumentError("WarpPoints: warped_points must not be null");
  if ((normals == nullptr) != (warped_normals == nullptr))
    return InvalidArgumentError("WarpPoints: give both normals and warped_normals, or neither");
  const size_t n = static_cast<size_t>(num_points);
  if (skin_nodes.count() < n || skin_weights.count() < n || points.count() < n || warped_points->count() < n ||
      (normals != nullptr && (normals->count() < n || warped_normals->count() < n)))
    return InvalidArgumentError(fmt::format("WarpPoints: a point, skinning or output buffer holds fewer than {} elements",
                                            num_points));
  if (warp.num_nodes < 1 || node_positions.count() < static_cast<size_t>(warp.num_nodes) ||
      warp.rotations.count() < 9 * static_cast<size_t>(warp.num_nodes) ||
      warp.translations.count() < static_cast<size_t>(warp.num_nodes) || warp.global.count() < 12)
    return InvalidArgumentError(fmt::format(
        "WarpPoints: the warp field ({} nodes) and the node positions ({}) do not match", warp.num_nodes,
        node_positions.count()));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel kernel, registry.GetKernel("warp_mesh"));
  const bool with_normals = normals != nullptr;
  const ::cl::Buffer& normals_in = with_normals ? normals->get() : points.get();
  const ::cl::Buffer& normals_out = with_normals ? warped_normals->get() : warped_points->get();
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(kernel, node_positions.get(), warp.rotations.get(), warp.translations.get(),
                                            warp.global.get(), skin_nodes.get(), skin_weights.get(), points.get(),
                                            normals_in, static_cast<cl_int>(num_points),
                                            static_cast<cl_int>(with_normals ? 1 : 0), warped_points->get(),
                                            normals_out));
  constexpr size_t kGroup = 64;
  const size_t global = (n + kGroup - 1) / kGroup * kGroup;
  return HOLOCAP_CL(registry.context().queue().enqueueNDRangeKernel(kernel, ::cl::NullRange, ::cl::NDRange(global),
                                                                    ::cl::NDRange(kGroup)));
}

Status WarpMesh(cl::ProgramRegistry& registry, const DeviceGraph& graph, const DeviceWarpField& warp,
                const cl::Buffer<cl::Float4>& vertices, const cl::Buffer<cl::Float4>* normals,
                cl::Buffer<cl::Float4>* warped_vertices, cl::Buffer<cl::Float4>* warped_normals) {
  if (warp.num_nodes != graph.num_nodes)
    return InvalidArgumentError(fmt::format("WarpMesh: the warp field has {} nodes, the graph {}", warp.num_nodes,
                                            graph.num_nodes));
  return WarpPoints(registry, graph.node_positions, warp, graph.vertex_nodes, graph.vertex_weights, vertices, normals,
                    graph.num_vertices, warped_vertices, warped_normals);
}

Result<TriangleMesh> WarpMesh(cl::ProgramRegistry& registry, const TriangleMesh& key_mesh,
                              const fusion::DeformationGraph& graph, const fusion::WarpField& warp) {
  const int nv = static_cast<int>(key_mesh.vertices.size());
  if (graph.num_vertices() != nv)
    return InvalidArgumentError(fmt::format(
        "WarpMesh: the graph skins {} vertices but the mesh has {}; build the graph from this mesh",
        graph.num_vertices(), nv));
  if (warp.num_nodes() != graph.num_nodes())
    return InvalidArgumentError(fmt::format("WarpMesh: the warp field has {} nodes, the graph {}", warp.num_nodes(),
                                            graph.num_nodes()));
  const bool with_normals = !key_mesh.normals.empty();
  if (with_normals && key_mesh.normals.size() != key_mesh.vertices.size())
    return InvalidArgumentError(fmt::format("WarpMesh: the mesh has {} normals for {} vertices",
                                            key_mesh.normals.size(), nv));
  const cl::Context& ctx = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(const DeviceGraph dg, DeviceGraph::Upload(ctx, graph));
  HOLOCAP_ASSIGN_OR_RETURN(const DeviceWarpField dw, DeviceWarpField::Upload(ctx, warp));
  std::vector<cl::Float4> host(nv);
  for (int v = 0; v < nv; ++v) host[v] = {key_mesh.vertices[v].x(), key_mesh.vertices[v].y(), key_mesh.vertices[v].z(), 1.0f};
  HOLOCAP_ASSIGN_OR_RETURN(auto vertices, cl::Buffer<cl::Float4>::Create(ctx, nv, CL_MEM_READ_ONLY));
  HOLOCAP_ASSIGN_OR_RETURN(auto warped_vertices, cl::Buffer<cl::Float4>::Create(ctx, nv, CL_MEM_WRITE_ONLY));
  HOLOCAP_RETURN_IF_ERROR(vertices.Write(ctx, host));
  cl::Buffer<cl::Float4> normals, warped_normals;
  if (with_normals) {
    for (int v = 0; v < nv; ++v) host[v] = {key_mesh.normals[v].x(), key_mesh.normals[v].y(), key_mesh.normals[v].z(), 0.0f};
    HOLOCAP_ASSIGN_OR_RETURN(normals, cl::Buffer<cl::Float4>::Create(ctx, nv, CL_MEM_READ_ONLY));
    HOLOCAP_ASSIGN_OR_RETURN(warped_normals, cl::Buffer<cl::Float4>::Create(ctx, nv, CL_MEM_WRITE_ONLY));
    HOLOCAP_RETURN_IF_ERROR(normals.Write(ctx, host));
  }
  HOLOCAP_RETURN_IF_ERROR(WarpMesh(registry, dg, dw, vertices, with_normals ? &normals : nullptr, &warped_vertices,
                                   with_normals ? &warped_normals : nullptr));
  TriangleMesh out = key_mesh;
  HOLOCAP_RETURN_IF_ERROR(warped_vertices.Read(ctx, host));
  for (int v = 0; v < nv; ++v) out.vertices[v] = Eigen::Vector3f(host[v].x, host[v].y, host[v].z);
  if (with_normals) {
    HOLOCAP_RETURN_IF_ERROR(warped_normals.Read(ctx, host));
    for (int v = 0; v < nv; ++v) out.normals[v] = Eigen::Vector3f(host[v].x, host[v].y, host[v].z);
  }
  return out;
}

}  // namespace holocap::solver
