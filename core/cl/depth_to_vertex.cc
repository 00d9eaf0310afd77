#include "core/cl/depth_to_vertex.h"

#include <fmt/format.h>

namespace holocap::cl {

Status EnqueueDepthToVertex(const Context& ctx, const ::cl::Kernel& kernel, const Buffer<cl_ushort>& depth,
                            const Buffer<CameraParams>& camera, int width, int height,
                            const Buffer<Float4>& vertex) {
  const size_t n = static_cast<size_t>(width) * height;
  if (depth.count() < n || vertex.count() < n)
    return InvalidArgumentError("EnqueueDepthToVertex: buffers smaller than the image");
  ::cl::Kernel k = kernel;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(0, depth.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(1, camera.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(2, vertex.get())));
  return HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(k, ::cl::NullRange, ::cl::NDRange(width, height)));
}

Result<Image<Float4>> DepthToVertex(ProgramRegistry& registry, const DepthImage& depth,
                                    const CameraModel& camera, const DepthToVertexOptions& options) {
  if (!camera.distortion.IsNone())
    return InvalidArgumentError("DepthToVertex: the camera has lens distortion; undistort the depth first "
                                "(RemapDepthNearest with CameraModel::BuildUndistortMap)");
  if (camera.width != depth.width() || camera.height != depth.height())
    return InvalidArgumentError(fmt::format("DepthToVertex: depth is {}x{} but the camera is {}x{}", depth.width(),
                                            depth.height(), camera.width, camera.height));
  HOLOCAP_RETURN_IF_ERROR(camera.Validate());
  const Context& ctx = registry.context();
  const size_t n = depth.counts.size();
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel kernel, registry.GetKernel("depth_to_vertex"));
  HOLOCAP_ASSIGN_OR_RETURN(auto depth_buf, Buffer<cl_ushort>::Create(ctx, n, CL_MEM_READ_ONLY));
  HOLOCAP_ASSIGN_OR_RETURN(auto camera_buf, Buffer<CameraParams>::Create(ctx, 1, CL_MEM_READ_ONLY));
  HOLOCAP_ASSIGN_OR_RETURN(auto vertex_buf, Buffer<Float4>::Create(ctx, n, CL_MEM_WRITE_ONLY));
  const CameraParams params = MakeCameraParams(camera, depth.unit_m, options.min_depth_m, options.max_depth_m);
  HOLOCAP_RETURN_IF_ERROR(depth_buf.Write(ctx, depth.counts.pixels()));
  HOLOCAP_RETURN_IF_ERROR(camera_buf.Write(ctx, std::span<const CameraParams>(&params, 1)));
  HOLOCAP_RETURN_IF_ERROR(EnqueueDepthToVertex(ctx, kernel, depth_buf, camera_buf, depth.width(), depth.height(),
                                               vertex_buf));
  Image<Float4> out(depth.width(), depth.height());
  HOLOCAP_RETURN_IF_ERROR(vertex_buf.Read(ctx, out.pixels()));
  return out;
}

}  // namespace holocap::cl
