// OpenCL error codes as Status values, carrying the failing call's text (CLBlast's habit):
//   HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(clSetKernelArg(kernel, 0, sizeof(cl_mem), &depth)));
//   → "device error: clSetKernelArg(kernel, 0, sizeof(cl_mem), &depth): CL_INVALID_MEM_OBJECT (-38)"
#pragma once

#include <string_view>

#include "core/status.h"

namespace holocap::cl {

// "CL_INVALID_VALUE" for -30; "CL_UNKNOWN_ERROR" for codes the header does not name.
std::string_view ClErrorName(int code);

// OK for CL_SUCCESS, else kDeviceError "<call_text>: <name> (<code>)".
Status ClStatus(int code, std::string_view call_text);

}  // namespace holocap::cl

#define HOLOCAP_CL(call) ::holocap::cl::ClStatus((call), #call)
