// Builds each embedded OpenCL program once per (program, options) and hands out kernels.
// WarmUp() at process start builds everything, so no frame pays for a compile. On PoCL the disk
// cache is PoCL's own (POCL_CACHE_DIR, configs/pocl.env).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto registry, cl::ProgramRegistry::Create(ctx, {core::EmbeddedKernels()}));
//   HOLOCAP_RETURN_IF_ERROR(registry->WarmUp());
//   HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel k, registry->GetKernel("depth_to_vertex"));
//
// Setting HOLOCAP_KERNEL_DIR=<source root> reads each part from disk instead, for kernel work.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "core/cl/context.h"
#include "core/cl/embedded_program.h"
#include "core/status.h"

namespace holocap::cl {

struct BuildOptions {
  std::vector<std::pair<std::string, std::string>> defines;  // -DNAME=VALUE
  std::string extra;                                         // appended verbatim
  // The full option string: "-cl-std=CL1.2 -DNAME=VALUE ... <extra>".
  std::string ToString() const;
};

class ProgramRegistry {
 public:
  using ProgramSet = std::span<const EmbeddedProgram>;

  // kInvalidArgument when two sets define the same program name.
  static Result<std::unique_ptr<ProgramRegistry>> Create(const Context& context,
                                                         std::vector<ProgramSet> programs);

  // Builds every program with default options. Returns the first failure.
  Status WarmUp();

  // A fresh kernel object (kernels are not thread-safe to set arguments on; programs are shared).
  // `kernel` defaults to the program's own name. kNotFound for an unknown program or kernel;
  // kDeviceError carrying the program name, options and full build log when the build fails.
  Result<::cl::Kernel> GetKernel(std::string_view program, const BuildOptions& options = {});
  Result<::cl::Kernel> GetKernel(std::string_view program, std::string_view kernel,
                                 const BuildOptions& options);

  // The composed source of a program as it is handed to the compiler.
  Result<std::string> Source(std::string_view program) const;

  std::vector<std::string> ProgramNames() const;
  const Context& context() const { return context_; }
  // Programs built so far (each (name, options) pair counts once).
  size_t BuildCount() const;

 private:
  explicit ProgramRegistry(const Context& context) : context_(context) {}
  Result<::cl::Program> Build(std::string_view program, const BuildOptions& options);

  Context context_;
  std::map<std::string, const EmbeddedProgram*, std::less<>> programs_;
  mutable std::mutex mutex_;
  std::map<std::pair<std::string, std::string>, ::cl::Program> built_;
};

}  // namespace holocap::cl
