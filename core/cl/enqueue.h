// EnqueueRange(ctx, kernel, n): a 1-D launch of at least n work-items, in work-groups of
// kRangeGroup, on the context's queue; n = 0 enqueues nothing. The global size is n rounded up to
// a multiple of kRangeGroup, so the kernel must return for get_global_id(0) >= its count (every
// kernel launched this way checks it).
//
// Why a fixed work-group size: with a null local size PoCL picks one that divides the global size
// and compiles a kernel specialisation for each new one (its cache holds one per size). A launch
// whose size follows the data (cubes, vertices) then paid a JIT compile of 100-200 ms in most
// frames (warp_cubes: 263 specialisations in one cache; docs/benchmarks.md).
#pragma once

#include <cstddef>

#include "core/cl/cl_status.h"
#include "core/cl/context.h"

namespace holocap::cl {

inline constexpr size_t kRangeGroup = 64;

inline Status EnqueueRange(const Context& ctx, ::cl::Kernel& kernel, size_t n) {
  if (n == 0) return OkStatus();
  const size_t global = (n + kRangeGroup - 1) / kRangeGroup * kRangeGroup;
  return HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(kernel, ::cl::NullRange, ::cl::NDRange(global),
                                                     ::cl::NDRange(kRangeGroup)));
}

}  // namespace holocap::cl
