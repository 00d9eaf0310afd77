// OpenCL platform and device discovery, and the process's context and in-order queue.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(cl::Context ctx, cl::Context::Create({.device_index = -1}));
//   spdlog::info("OpenCL device: {}", ctx.info().name);
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/cl/opencl.h"
#include "core/status.h"

namespace holocap::cl {

struct DeviceInfo {
  int index = 0;               // global index over all platforms, as `holocap devices` prints it
  int platform_index = 0;
  std::string platform_name;
  std::string platform_version;
  std::string name;
  std::string vendor;
  std::string type;            // "CPU", "GPU", "accelerator", "other"
  std::string device_version;  // "OpenCL 3.0 PoCL ..."
  std::string opencl_c_version;  // "OpenCL C 1.2 ..."
  std::string driver_version;
  uint32_t compute_units = 0;
  uint64_t global_memory_bytes = 0;
  uint64_t local_memory_bytes = 0;
  uint64_t max_allocation_bytes = 0;
  size_t max_work_group_size = 0;
  bool int64_atomics = false;  // cl_khr_int64_base_atomics
  bool int64_extended_atomics = false;  // cl_khr_int64_extended_atomics (64-bit atom_min/max)
  bool fp64 = false;           // cl_khr_fp64
};

// Every device of every platform. An empty list (no ICD installed) is not an error.
Result<std::vector<DeviceInfo>> ListDevices();

// The index chosen when none is requested: $HOLOCAP_DEVICE when set, else the first GPU, else
// device 0. kNotFound when there is no device; kInvalidArgument for a malformed $HOLOCAP_DEVICE.
Result<int> DefaultDeviceIndex(const std::vector<DeviceInfo>& devices);

struct ContextOptions {
  int device_index = -1;   // -1: DefaultDeviceIndex()
  bool profiling = false;  // CL_QUEUE_PROFILING_ENABLE
};

class Context {
 public:
  // kNotFound for a missing device (the message lists what exists), kDeviceError otherwise.
  static Result<Context> Create(const ContextOptions& options = {});

  const DeviceInfo& info() const { return *info_; }
  const ::cl::Context& context() const { return context_; }
  const ::cl::Device& device() const { return device_; }
  const ::cl::CommandQueue& queue() const { return queue_; }

  // Waits for all queued work.
  Status Finish() const;

 private:
  std::shared_ptr<const DeviceInfo> info_;
  ::cl::Context context_;
  ::cl::Device device_;
  ::cl::CommandQueue queue_;
};

}  // namespace holocap::cl
