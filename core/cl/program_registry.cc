#include "core/cl/program_registry.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "core/cl/cl_status.h"
#include "core/elapsed.h"

namespace holocap::cl {

std::string BuildOptions::ToString() const {
  std::string s = "-cl-std=CL1.2";
  for (const auto& [name, value] : defines) {
    s += " -D" + name;
    if (!value.empty()) s += "=" + value;
  }
  if (!extra.empty()) s += " " + extra;
  return s;
}

Result<std::unique_ptr<ProgramRegistry>> ProgramRegistry::Create(const Context& context,
                                                                 std::vector<ProgramSet> programs) {
  std::unique_ptr<ProgramRegistry> r(new ProgramRegistry(context));
  for (const ProgramSet& set : programs) {
    for (const EmbeddedProgram& p : set) {
      if (!r->programs_.emplace(std::string(p.name), &p).second)
        return InvalidArgumentError(fmt::format("OpenCL program '{}' is embedded twice", p.name));
    }
  }
  return r;
}

Result<std::string> ProgramRegistry::Source(std::string_view program) const {
  const auto it = programs_.find(program);
  if (it == programs_.end()) return NotFoundError(fmt::format("no embedded OpenCL program '{}'", program));
  const char* dir = std::getenv("HOLOCAP_KERNEL_DIR");
  std::string source;
  for (const EmbeddedSourcePart& part : it->second->parts) {
    source += fmt::format("#line 1 \"{}\"\n", part.path);
    if (dir && *dir) {
      const std::string path = fmt::format("{}/{}", dir, part.path);
      std::ifstream in(path);
      if (!in) return NotFoundError(fmt::format("HOLOCAP_KERNEL_DIR: cannot read {}", path));
      std::stringstream ss;
      ss << in.rdbuf();
      source += ss.str();
    } else {
      source += part.text;
    }
    source += "\n";
  }
  return source;
}

Result<::cl::Program> ProgramRegistry::Build(std::string_view program, const BuildOptions& options) {
  const std::string opts = options.ToString();
  const auto key = std::make_pair(std::string(program), opts);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto it = built_.find(key); it != built_.end()) return it->second;
  }
  HOLOCAP_ASSIGN_OR_RETURN(std::string source, Source(program));
  const auto start = std::chrono::steady_clock::now();
  cl_int err = CL_SUCCESS;
  ::cl::Program p(context_.context(), source, /*build=*/false, &err);
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(err).WithContext(fmt::format("creating program '{}'", program)));
  err = p.build(std::vector<::cl::Device>{context_.device()}, opts.c_str());
  if (err != CL_SUCCESS) {
    std::string log;
    p.getBuildInfo(context_.device(), CL_PROGRAM_BUILD_LOG, &log);
    return DeviceError(fmt::format("building OpenCL program '{}' with options '{}' on '{}' failed: {} ({})\n"
                                   "build log:\n{}",
                                   program, opts, context_.info().name, ClErrorName(err), err, log));
  }
  const double ms = MillisecondsSince(start);
  spdlog::debug("built OpenCL program '{}' [{}] in {:.1f} ms", program, opts, ms);
  std::lock_guard<std::mutex> lock(mutex_);
  return built_.emplace(key, p).first->second;
}

Status ProgramRegistry::WarmUp() {
  for (const auto& [name, program] : programs_) {
    HOLOCAP_ASSIGN_OR_RETURN(::cl::Program p, Build(name, {}));
    (void)p;
  }
  return OkStatus();
}

Result<::cl::Kernel> ProgramRegistry::GetKernel(std::string_view program, const BuildOptions& options) {
  return GetKernel(program, program, options);
}

Result<::cl::Kernel> ProgramRegistry::GetKernel(std::string_view program, std::string_view kernel,
                                                const BuildOptions& options) {
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Program p, Build(program, options));
  cl_int err = CL_SUCCESS;
  ::cl::Kernel k(p, std::string(kernel).c_str(), &err);
  if (err == CL_INVALID_KERNEL_NAME)
    return NotFoundError(fmt::format("OpenCL program '{}' has no kernel '{}'", program, kernel));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(err).WithContext(fmt::format("kernel '{}'", kernel)));
  return k;
}

std::vector<std::string> ProgramRegistry::ProgramNames() const {
  std::vector<std::string> names;
  for (const auto& [name, p] : programs_) names.push_back(name);
  return names;
}

size_t ProgramRegistry::BuildCount() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return built_.size();
}

}  // namespace holocap::cl
