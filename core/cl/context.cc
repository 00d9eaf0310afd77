#include "core/cl/context.h"

#include <fmt/format.h>

#include <cstdlib>

#include "core/cl/cl_status.h"

namespace holocap::cl {
namespace {

std::string TypeName(cl_device_type type) {
  if (type & CL_DEVICE_TYPE_GPU) return "GPU";
  if (type & CL_DEVICE_TYPE_CPU) return "CPU";
  if (type & CL_DEVICE_TYPE_ACCELERATOR) return "accelerator";
  return "other";
}

std::string Trim(std::string s) {
  while (!s.empty() && (s.back() == '\0' || s.back() == ' ')) s.pop_back();
  return s;
}

struct Enumerated {
  DeviceInfo info;
  ::cl::Device device;
};

Result<std::vector<Enumerated>> Enumerate() {
  std::vector<::cl::Platform> platforms;
  const cl_int err = ::cl::Platform::get(&platforms);
  std::vector<Enumerated> out;
  // ocl-icd returns CL_PLATFORM_NOT_FOUND_KHR (-1001) when no ICD is installed: an empty list.
  if (err == -1001 || platforms.empty()) return out;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(err));
  for (size_t p = 0; p < platforms.size(); ++p) {
    std::vector<::cl::Device> devices;
    const cl_int derr = platforms[p].getDevices(CL_DEVICE_TYPE_ALL, &devices);
    if (derr == CL_DEVICE_NOT_FOUND) continue;
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(derr));
    for (::cl::Device& d : devices) {
      DeviceInfo info;
      info.index = static_cast<int>(out.size());
      info.platform_index = static_cast<int>(p);
      info.platform_name = Trim(platforms[p].getInfo<CL_PLATFORM_NAME>());
      info.platform_version = Trim(platforms[p].getInfo<CL_PLATFORM_VERSION>());
      info.name = Trim(d.getInfo<CL_DEVICE_NAME>());
      info.vendor = Trim(d.getInfo<CL_DEVICE_VENDOR>());
      info.type = TypeName(d.getInfo<CL_DEVICE_TYPE>());
      info.device_version = Trim(d.getInfo<CL_DEVICE_VERSION>());
      info.opencl_c_version = Trim(d.getInfo<CL_DEVICE_OPENCL_C_VERSION>());
      info.driver_version = Trim(d.getInfo<CL_DRIVER_VERSION>());
      info.compute_units = d.getInfo<CL_DEVICE_MAX_COMPUTE_UNITS>();
      info.global_memory_bytes = d.getInfo<CL_DEVICE_GLOBAL_MEM_SIZE>();
      info.local_memory_bytes = d.getInfo<CL_DEVICE_LOCAL_MEM_SIZE>();
      info.max_allocation_bytes = d.getInfo<CL_DEVICE_MAX_MEM_ALLOC_SIZE>();
      info.max_work_group_size = d.getInfo<CL_DEVICE_MAX_WORK_GROUP_SIZE>();
      const std::string ext = d.getInfo<CL_DEVICE_EXTENSIONS>();
      info.int64_atomics = ext.find("cl_khr_int64_base_atomics") != std::string::npos;
      info.int64_extended_atomics = ext.find("cl_khr_int64_extended_atomics") != std::string::npos;
      info.fp64 = ext.find("cl_khr_fp64") != std::string::npos;
      out.push_back({std::move(info), d});
    }
  }
  return out;
}

std::string DeviceList(const std::vector<DeviceInfo>& devices) {
  std::string s;
  for (const DeviceInfo& d : devices) s += fmt::format("{}[{}] {} ({})", s.empty() ? "" : ", ", d.index, d.name, d.type);
  return s.empty() ? "none" : s;
}

}  // namespace

Result<std::vector<DeviceInfo>> ListDevices() {
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<Enumerated> all, Enumerate());
  std::vector<DeviceInfo> out;
  for (Enumerated& e : all) out.push_back(std::move(e.info));
  return out;
}

Result<int> DefaultDeviceIndex(const std::vector<DeviceInfo>& devices) {
  if (devices.empty())
    return NotFoundError("no OpenCL device found: install pocl-opencl-icd (CPU) or a GPU vendor's ICD; "
                         "`clinfo` lists what the loader sees");
  if (const char* env = std::getenv("HOLOCAP_DEVICE"); env && *env) {
    char* end = nullptr;
    const long v = std::strtol(env, &end, 10);
    if (*end != '\0' || v < 0)
      return InvalidArgumentError(fmt::format("HOLOCAP_DEVICE='{}': expected a device index from `holocap devices`", env));
    if (v >= static_cast<long>(devices.size()))
      return NotFoundError(fmt::format("HOLOCAP_DEVICE={}: no such device; devices: {}", v, DeviceList(devices)));
    return static_cast<int>(v);
  }
  for (const DeviceInfo& d : devices)
    if (d.type == "GPU") return d.index;
  return 0;
}

Result<Context> Context::Create(const ContextOptions& options) {
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<Enumerated> all, Enumerate());
  std::vector<DeviceInfo> infos;
  for (const Enumerated& e : all) infos.push_back(e.info);
  int index = options.device_index;
  if (index < 0) {
    HOLOCAP_ASSIGN_OR_RETURN(index, DefaultDeviceIndex(infos));
  } else if (index >= static_cast<int>(all.size())) {
    return NotFoundError(fmt::format("--device {}: no such OpenCL device; devices: {}", index, DeviceList(infos)));
  }
  Context ctx;
  ctx.info_ = std::make_shared<const DeviceInfo>(all[index].info);
  ctx.device_ = all[index].device;
  cl_int err = CL_SUCCESS;
  ctx.context_ = ::cl::Context(ctx.device_, nullptr, nullptr, nullptr, &err);
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(err).WithContext(ctx.info_->name));
  const cl_command_queue_properties props = options.profiling ? CL_QUEUE_PROFILING_ENABLE : 0;
  ctx.queue_ = ::cl::CommandQueue(ctx.context_, ctx.device_, props, &err);
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(err).WithContext(ctx.info_->name));
  return ctx;
}

Status Context::Finish() const { return HOLOCAP_CL(queue_.finish()); }

}  // namespace holocap::cl
