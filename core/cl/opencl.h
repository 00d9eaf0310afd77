// The one place that includes the Khronos OpenCL C++ header, with its version macros set so the
// same binary runs on any OpenCL 1.2+ platform (PoCL, NVIDIA, AMD, Intel). TARGET 300 with
// MINIMUM 120 does not compile with Debian's header (libraries.md §2.1); 120/120 does.
#pragma once

#ifndef CL_HPP_TARGET_OPENCL_VERSION
#define CL_HPP_TARGET_OPENCL_VERSION 120
#endif
#ifndef CL_HPP_MINIMUM_OPENCL_VERSION
#define CL_HPP_MINIMUM_OPENCL_VERSION 120
#endif
#ifndef CL_TARGET_OPENCL_VERSION
#define CL_TARGET_OPENCL_VERSION 120
#endif
#define CL_HPP_ENABLE_SIZE_T_COMPATIBILITY 0

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
#pragma GCC diagnostic ignored "-Wignored-attributes"
#include <CL/opencl.hpp>
#pragma GCC diagnostic pop
