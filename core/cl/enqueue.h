// EnqueueRange(ctx, kernel, n): a 1-D launch of n work-items with the implementation's work-group
// size on the context's queue; n = 0 enqueues nothing.
#pragma once

#include <cstddef>

#include "core/cl/cl_status.h"
#include "core/cl/context.h"

namespace holocap::cl {

inline Status EnqueueRange(const Context& ctx, ::cl::Kernel& kernel, size_t n) {
  if (n == 0) return OkStatus();
  return HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(kernel, ::cl::NullRange, ::cl::NDRange(n)));
}

}  // namespace holocap::cl
