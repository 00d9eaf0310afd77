// RealBuffer: a device buffer of `count` reals that kernels read as double when the device has
// cl_khr_fp64 and as float otherwise (the `real` type of the solver kernels). It is allocated as
// doubles so one allocation fits both; Write and Read convert on the host.
#pragma once

#include <algorithm>
#include <cstring>
#include <vector>

#include "core/cl/buffer.h"

namespace holocap::cl {

struct RealBuffer {
  Buffer<cl_double> buffer;
  bool fp64 = false;
  size_t count = 0;

  // Zero-filled. kDeviceError when the allocation fails.
  static Result<RealBuffer> Create(const Context& ctx, size_t count, bool fp64) {
    RealBuffer b;
    b.fp64 = fp64;
    b.count = count;
    HOLOCAP_ASSIGN_OR_RETURN(b.buffer, Buffer<cl_double>::Create(ctx, count));
    HOLOCAP_RETURN_IF_ERROR(b.buffer.Fill(ctx, 0.0));
    return b;
  }
  // Writes v (at most `count` values) from the start; the rest of the buffer becomes 0.
  Status Write(const Context& ctx, const std::vector<double>& v) const {
    std::vector<double> raw(buffer.count(), 0.0);
    if (fp64) {
      std::copy(v.begin(), v.end(), raw.begin());
    } else {
      std::vector<float> f(v.begin(), v.end());
      std::memcpy(raw.data(), f.data(), f.size() * sizeof(float));
    }
    return buffer.Write(ctx, raw);
  }
  // The first n values (all `count` by default) as doubles.
  Result<std::vector<double>> Read(const Context& ctx, size_t n) const {
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> raw, buffer.Download(ctx));
    if (fp64) return std::vector<double>(raw.begin(), raw.begin() + n);
    std::vector<float> f(n);
    std::memcpy(f.data(), raw.data(), n * sizeof(float));
    return std::vector<double>(f.begin(), f.end());
  }
  Result<std::vector<double>> Read(const Context& ctx) const { return Read(ctx, count); }
};

}  // namespace holocap::cl
