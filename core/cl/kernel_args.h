// SetKernelArgs(kernel, a, b, c): sets arguments 0, 1, 2, … in order and returns the first
// failure as a Status carrying the call text (HOLOCAP_CL).
#pragma once

#include "core/cl/cl_status.h"
#include "core/cl/opencl.h"

namespace holocap::cl {

template <class... Args>
Status SetKernelArgs(::cl::Kernel& kernel, const Args&... args) {
  cl_uint index = 0;
  Status status;
  ((status.ok() ? (void)(status = HOLOCAP_CL(kernel.setArg(index++, args))) : (void)0), ...);
  return status;
}

}  // namespace holocap::cl
