// RAII device buffers of `count` elements of T (released with the object; copies share the same
// cl_mem, as ::cl::Buffer does).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto depth, cl::Buffer<uint16_t>::Create(ctx, w * h, CL_MEM_READ_ONLY));
//   HOLOCAP_RETURN_IF_ERROR(depth.Write(ctx, image.counts.pixels()));
#pragma once

#include <fmt/format.h>

#include <span>
#include <vector>

#include "core/cl/cl_status.h"
#include "core/cl/context.h"

namespace holocap::cl {

template <class T>
class Buffer {
 public:
  Buffer() = default;

  static Result<Buffer> Create(const Context& ctx, size_t count, cl_mem_flags flags = CL_MEM_READ_WRITE) {
    if (count == 0) return InvalidArgumentError("cl::Buffer: zero-sized buffer");
    const size_t bytes = count * sizeof(T);
    if (bytes > ctx.info().max_allocation_bytes)
      return DeviceError(fmt::format("cl::Buffer: {} bytes exceed the device's max allocation of {} bytes",
                                     bytes, ctx.info().max_allocation_bytes));
    cl_int err = CL_SUCCESS;
    Buffer b;
    b.buffer_ = ::cl::Buffer(ctx.context(), flags, bytes, nullptr, &err);
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(err).WithContext(fmt::format("allocating {} bytes", bytes)));
    b.count_ = count;
    return b;
  }

  size_t count() const { return count_; }
  size_t bytes() const { return count_ * sizeof(T); }
  const ::cl::Buffer& get() const { return buffer_; }
  cl_mem mem() const { return buffer_(); }

  // Blocking copies; `data` must hold exactly count() elements unless `offset` is given.
  Status Write(const Context& ctx, std::span<const T> data, size_t offset = 0) const {
    if (offset + data.size() > count_) return InvalidArgumentError("cl::Buffer::Write: out of range");
    return HOLOCAP_CL(ctx.queue().enqueueWriteBuffer(buffer_, CL_TRUE, offset * sizeof(T),
                                                     data.size() * sizeof(T), data.data()));
  }
  Status Read(const Context& ctx, std::span<T> data, size_t offset = 0) const {
    if (offset + data.size() > count_) return InvalidArgumentError("cl::Buffer::Read: out of range");
    return HOLOCAP_CL(ctx.queue().enqueueReadBuffer(buffer_, CL_TRUE, offset * sizeof(T),
                                                    data.size() * sizeof(T), data.data()));
  }
  Result<std::vector<T>> Download(const Context& ctx) const {
    std::vector<T> out(count_);
    HOLOCAP_RETURN_IF_ERROR(Read(ctx, out));
    return out;
  }
  // Fills every element with `value` on the device (no host copy). OpenCL allows pattern sizes
  // of 1, 2, 4, …, 128 bytes only; other element types need a kernel.
  Status Fill(const Context& ctx, const T& value) const {
    static_assert(sizeof(T) <= 128 && (sizeof(T) & (sizeof(T) - 1)) == 0,
                  "clEnqueueFillBuffer needs a power-of-two pattern size");
    return HOLOCAP_CL(ctx.queue().enqueueFillBuffer(buffer_, value, 0, bytes()));
  }

 private:
  ::cl::Buffer buffer_;
  size_t count_ = 0;
};

// Grows *b to hold n elements (at least 1); keeps it, contents and all, when it already does. For
// work buffers that are reused across frames and only ever need to get larger.
template <class T>
Status GrowBuffer(const Context& ctx, size_t n, Buffer<T>* b, cl_mem_flags flags = CL_MEM_READ_WRITE) {
  if (b->count() >= n && b->count() > 0) return OkStatus();
  HOLOCAP_ASSIGN_OR_RETURN(*b, Buffer<T>::Create(ctx, n > 0 ? n : 1, flags));
  return OkStatus();
}

}  // namespace holocap::cl
