#include "fusion/extract_mesh.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <span>
#include <tuple>
#include <vector>

#include "core/cl/buffer.h"
#include "core/cl/cl_status.h"
#include "core/cl/kernel_args.h"

namespace holocap::fusion {
namespace {

constexpr size_t kGroup = 512;     // MC_GROUP in marching_cubes.cl: mc_classify, one work-item per voxel
constexpr size_t kEmitGroup = 64;  // MC_ROWS: the emit kernels, one work-item per 8-voxel x-row

}  // namespace

Result<TriangleMesh> ExtractMesh(cl::ProgramRegistry& registry, const TsdfVolume& volume,
                                 const ExtractMeshOptions& options) {
  if (!std::isfinite(options.min_weight) || options.min_weight < 0)
    return InvalidArgumentError(
        fmt::format("ExtractMeshOptions.min_weight = {}: must be finite and >= 0", options.min_weight));
  const cl::Context& ctx = registry.context();
  if (ctx.info().max_work_group_size < kGroup)
    return DeviceError(fmt::format("ExtractMesh: device '{}' allows {} work-items per group, marching cubes needs {}",
                                   ctx.info().name, ctx.info().max_work_group_size, kGroup));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel classify, registry.GetKernel("marching_cubes", "mc_classify", {}));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel emit_v, registry.GetKernel("marching_cubes", "mc_emit_vertices", {}));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel emit_t, registry.GetKernel("marching_cubes", "mc_emit_triangles", {}));
  HOLOCAP_ASSIGN_OR_RETURN(const int n, volume.NumBricks());
  TriangleMesh mesh;
  if (n == 0) return mesh;
  const auto& q = ctx.queue();
  const size_t voxels = static_cast<size_t>(n) * kBrickVoxels;
  HOLOCAP_ASSIGN_OR_RETURN(auto info, cl::Buffer<cl_uint>::Create(ctx, voxels));
  HOLOCAP_ASSIGN_OR_RETURN(auto counts, cl::Buffer<cl_int>::Create(ctx, 2 * static_cast<size_t>(n)));
  HOLOCAP_RETURN_IF_ERROR(info.Fill(ctx, 0u));
  HOLOCAP_RETURN_IF_ERROR(counts.Fill(ctx, 0));
  const cl_float min_weight = options.min_weight;
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(classify, volume.hash_keys().get(), volume.hash_values().get(),
                                  volume.brick_coords().get(), volume.voxels().get(), volume.params_buffer().get(),
                                  min_weight, info.get(), counts.get()));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(q.enqueueNDRangeKernel(classify, ::cl::NullRange, ::cl::NDRange(voxels), ::cl::NDRange(kGroup))));

  // Host prefix sums over bricks: the only round trip (2 ints per brick and its coordinates back,
  // 4 ints per non-empty brick out). The non-empty bricks are ordered by brick coordinate (z, y, x),
  // not by pool slot: slots come from atomic_inc in whatever order the allocating work-items ran,
  // so slot order would make the mesh's vertex order (and everything built on it) differ run to run.
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_int> c, counts.Download(ctx));
  std::vector<cl_int> coords(4 * static_cast<size_t>(n));
  HOLOCAP_RETURN_IF_ERROR(volume.brick_coords().Read(ctx, std::span<cl_int>(coords)));
  std::vector<cl_int> slots;
  for (int s = 0; s < n; ++s)
    if (c[2 * s] != 0 || c[2 * s + 1] != 0) slots.push_back(s);
  std::sort(slots.begin(), slots.end(), [&coords](cl_int a, cl_int b) {
    const cl_int* pa = &coords[4 * static_cast<size_t>(a)];
    const cl_int* pb = &coords[4 * static_cast<size_t>(b)];
    return std::tie(pa[2], pa[1], pa[0]) < std::tie(pb[2], pb[1], pb[0]);
  });
  std::vector<cl_int> active;
  active.reserve(4 * slots.size());
  int64_t total_v = 0;
  int64_t total_t = 0;
  for (const cl_int s : slots) {
    active.insert(active.end(), {s, static_cast<cl_int>(total_v), static_cast<cl_int>(total_t), 0});
    total_v += c[2 * s];
    total_t += c[2 * s + 1];
  }
  if (total_t == 0) return mesh;
  if (3 * total_t > INT32_MAX || 3 * total_v > INT32_MAX)
    return DeviceError(fmt::format("ExtractMesh: {} vertices / {} triangles exceed 32-bit indexing", total_v, total_t));
  const size_t num_active = active.size() / 4;
  HOLOCAP_ASSIGN_OR_RETURN(auto active_buf, cl::Buffer<cl_int>::Create(ctx, active.size(), CL_MEM_READ_ONLY));
  HOLOCAP_RETURN_IF_ERROR(active_buf.Write(ctx, active));
  HOLOCAP_ASSIGN_OR_RETURN(auto vertex_base, cl::Buffer<cl_int>::Create(ctx, voxels));
  HOLOCAP_ASSIGN_OR_RETURN(auto positions, cl::Buffer<cl_float>::Create(ctx, 3 * total_v));
  HOLOCAP_ASSIGN_OR_RETURN(auto normals, cl::Buffer<cl_float>::Create(ctx, 3 * total_v));
  HOLOCAP_ASSIGN_OR_RETURN(auto colors, cl::Buffer<cl_uint>::Create(ctx, total_v));
  HOLOCAP_ASSIGN_OR_RETURN(auto triangles, cl::Buffer<cl_int>::Create(ctx, 3 * total_t));
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(emit_v, volume.hash_keys().get(), volume.hash_values().get(),
                                  volume.brick_coords().get(), volume.voxels().get(), volume.params_buffer().get(),
                                  min_weight, info.get(), active_buf.get(), vertex_base.get(), positions.get(),
                                  normals.get(), colors.get()));
  const ::cl::NDRange global(num_active * kEmitGroup);
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(q.enqueueNDRangeKernel(emit_v, ::cl::NullRange, global, ::cl::NDRange(kEmitGroup))));
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(emit_t, volume.hash_keys().get(), volume.hash_values().get(),
                                  volume.brick_coords().get(), volume.params_buffer().get(), info.get(),
                                  active_buf.get(), vertex_base.get(), triangles.get()));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(q.enqueueNDRangeKernel(emit_t, ::cl::NullRange, global, ::cl::NDRange(kEmitGroup))));

  mesh.vertices.resize(total_v);
  mesh.triangles.resize(total_t);
  static_assert(sizeof(Eigen::Vector3f) == 3 * sizeof(float) && sizeof(Eigen::Vector3i) == 3 * sizeof(int));
  HOLOCAP_RETURN_IF_ERROR(positions.Read(ctx, std::span<cl_float>(mesh.vertices.data()->data(), 3 * total_v)));
  HOLOCAP_RETURN_IF_ERROR(triangles.Read(ctx, std::span<cl_int>(mesh.triangles.data()->data(), 3 * total_t)));
  if (options.normals) {
    mesh.normals.resize(total_v);
    HOLOCAP_RETURN_IF_ERROR(normals.Read(ctx, std::span<cl_float>(mesh.normals.data()->data(), 3 * total_v)));
  }
  if (options.colors) {
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_uint> packed, colors.Download(ctx));
    mesh.colors.resize(total_v);
    for (int64_t i = 0; i < total_v; ++i)
      mesh.colors[i] = {static_cast<uint8_t>(packed[i] & 255u), static_cast<uint8_t>((packed[i] >> 8) & 255u),
                        static_cast<uint8_t>((packed[i] >> 16) & 255u)};
  }
  return mesh;
}

}  // namespace holocap::fusion
