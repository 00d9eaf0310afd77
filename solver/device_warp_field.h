// DeviceWarpField: the device copy of a fusion::WarpField (algorithm.md §4) in the layouts of
// solver/kernels/warp_mesh.cl. The non-rigid solver may own and update these buffers on the
// device; Write/Download move a host WarpField in and out.
//
// Shapes:
//   rotations     #N × 9 float, R_k row-major
//   translations  #N float4 (t_k, w = 0)
//   global        12 float, the global rigid transform [R | T] row-major 3×4 (applied last)
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(solver::DeviceWarpField device_warp, solver::DeviceWarpField::Create(ctx, graph.num_nodes()));
//   HOLOCAP_RETURN_IF_ERROR(device_warp.Write(ctx, warp));
#pragma once

#include <array>

#include "core/cl/buffer.h"
#include "core/cl/context.h"
#include "core/cl/depth_to_vertex.h"  // cl::Float4
#include "fusion/warp_field.h"

namespace holocap::solver {

struct DeviceWarpField {
  int num_nodes = 0;
  cl::Buffer<cl_float> rotations;
  cl::Buffer<cl::Float4> translations;
  cl::Buffer<cl_float> global;

  // Allocates buffers for `num_nodes` nodes (contents undefined until Write). kInvalidArgument
  // for num_nodes < 1, kDeviceError from OpenCL.
  [[nodiscard]] static Result<DeviceWarpField> Create(const cl::Context& ctx, int num_nodes);
  // Create + Write.
  [[nodiscard]] static Result<DeviceWarpField> Upload(const cl::Context& ctx, const fusion::WarpField& warp);

  // Blocking copy of `warp` (float). kInvalidArgument when warp.num_nodes() != num_nodes or the
  // translation count differs.
  [[nodiscard]] Status Write(const cl::Context& ctx, const fusion::WarpField& warp) const;
  // Blocking copy back (rotations as stored, not re-orthonormalised; global in double from float).
  [[nodiscard]] Result<fusion::WarpField> Download(const cl::Context& ctx) const;
};

// The 12 floats of `t` as [R | T] row-major 3×4 (the `global` layout).
std::array<float, 12> RowMajor3x4(const Transform& t);

}  // namespace holocap::solver
