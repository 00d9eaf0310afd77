// DepthToVertex: a depth map → camera-frame vertex map on the OpenCL device
// (core/kernels/depth_to_vertex.cl). The depth must be undistorted (RemapDepthNearest) first.
#pragma once

#include <limits>

#include "core/camera_model.h"
#include "core/cl/buffer.h"
#include "core/cl/camera_params.h"
#include "core/cl/program_registry.h"
#include "core/image.h"

namespace holocap::cl {

struct alignas(16) Float4 {
  float x, y, z, w;
};
static_assert(sizeof(Float4) == 16);

struct DepthToVertexOptions {
  double min_depth_m = 0.0;
  double max_depth_m = std::numeric_limits<float>::max();
};

// Device form: enqueues only, no host transfer. `depth` holds width·height counts; `vertex` the
// same number of Float4 (x, y, z, 1), or (0, 0, 0, 0) for invalid pixels.
Status EnqueueDepthToVertex(const Context& ctx, const ::cl::Kernel& kernel, const Buffer<cl_ushort>& depth,
                            const Buffer<CameraParams>& camera, int width, int height,
                            const Buffer<Float4>& vertex);

// Convenience: upload, run, download. kInvalidArgument when `camera` has distortion or does not
// match the image size.
Result<Image<Float4>> DepthToVertex(ProgramRegistry& registry, const DepthImage& depth,
                                    const CameraModel& camera, const DepthToVertexOptions& options = {});

}  // namespace holocap::cl
