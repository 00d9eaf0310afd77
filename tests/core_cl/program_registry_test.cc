#include "core/cl/program_registry.h"

#include "core/check.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>

#include "core_cl/core_cl_kernels.h"
#include "support/test_env.h"

namespace holocap::cl {
namespace {

using ::testing::HasSubstr;

Context MakeContext() {
  Result<Context> ctx = Context::Create();
  HOLOCAP_CHECK_OK(ctx.status());
  return std::move(ctx).value();
}

TEST(ContextTest, ListsAtLeastOneDeviceWithSaneInfo) {
  ASSERT_OK_AND_ASSIGN(std::vector<DeviceInfo> devices, ListDevices());
  ASSERT_FALSE(devices.empty()) << "no OpenCL device: is pocl-opencl-icd installed?";
  for (const DeviceInfo& d : devices) {
    EXPECT_FALSE(d.name.empty());
    EXPECT_GT(d.compute_units, 0u);
    EXPECT_GT(d.global_memory_bytes, 0u);
    EXPECT_GT(d.local_memory_bytes, 0u);
    EXPECT_THAT(d.opencl_c_version, HasSubstr("OpenCL C"));
  }
}

TEST(ContextTest, MissingDeviceIndexIsNotFoundAndListsDevices) {
  const Result<Context> ctx = Context::Create({.device_index = 999});
  ASSERT_FALSE(ctx.ok());
  EXPECT_EQ(ctx.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(ctx.status().message(), HasSubstr("devices: [0]"));
}

TEST(ContextTest, MalformedEnvironmentDeviceIsInvalidArgument) {
  ASSERT_OK_AND_ASSIGN(std::vector<DeviceInfo> devices, ListDevices());
  setenv("HOLOCAP_DEVICE", "gpu", 1);
  const Result<int> index = DefaultDeviceIndex(devices);
  unsetenv("HOLOCAP_DEVICE");
  ASSERT_FALSE(index.ok());
  EXPECT_EQ(index.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(index.status().message(), HasSubstr("HOLOCAP_DEVICE='gpu'"));
}

TEST(ProgramRegistryTest, WarmUpBuildsEveryProgramOnce) {
  const Context ctx = MakeContext();
  ASSERT_OK_AND_ASSIGN(auto registry, ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels()}));
  ASSERT_OK(registry->WarmUp());
  const size_t built = registry->BuildCount();
  EXPECT_EQ(built, core_cl::EmbeddedKernels().size());
  ASSERT_OK_AND_ASSIGN(::cl::Kernel k, registry->GetKernel("depth_to_vertex"));
  EXPECT_EQ(k.getInfo<CL_KERNEL_FUNCTION_NAME>().c_str(), std::string("depth_to_vertex"));
  EXPECT_EQ(registry->BuildCount(), built) << "a warmed-up kernel must not be rebuilt";
  // Options are part of the cache key.
  ASSERT_OK_AND_ASSIGN(k, registry->GetKernel("depth_to_vertex", {.defines = {{"HOLOCAP_TEST", "1"}}}));
  EXPECT_EQ(registry->BuildCount(), built + 1);
}

TEST(ProgramRegistryTest, EmbeddedSourceIsComposedWithLineMarkers) {
  const Context ctx = MakeContext();
  ASSERT_OK_AND_ASSIGN(auto registry, ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels()}));
  ASSERT_OK_AND_ASSIGN(std::string src, registry->Source("depth_to_vertex"));
  EXPECT_THAT(src, HasSubstr("#line 1 \"core/cl/kernels/camera.clh\""));
  EXPECT_THAT(src, HasSubstr("#line 1 \"core/kernels/depth_to_vertex.cl\""));
  EXPECT_LT(src.find("camera.clh"), src.find("depth_to_vertex.cl")) << "headers come first";
  EXPECT_EQ(core_cl::EmbeddedKernels()[0].sha256.size(), 64u);
}

constexpr std::string_view kBrokenText = "__kernel void broken(__global float* x) {\n  x[0] = undeclared_name;\n}\n";
constexpr EmbeddedSourcePart kBrokenParts[] = {{"tests/broken.cl", kBrokenText}};
constexpr EmbeddedProgram kBroken[] = {{"broken", kBrokenParts, ""}};

TEST(ProgramRegistryTest, BuildFailureCarriesNameOptionsAndLog) {
  const Context ctx = MakeContext();
  ASSERT_OK_AND_ASSIGN(auto registry, ProgramRegistry::Create(ctx, {kBroken}));
  const Result<::cl::Kernel> k = registry->GetKernel("broken", {.defines = {{"K_NODES", "4"}}});
  ASSERT_FALSE(k.ok());
  EXPECT_EQ(k.status().code(), StatusCode::kDeviceError);
  EXPECT_THAT(k.status().message(), HasSubstr("'broken'"));
  EXPECT_THAT(k.status().message(), HasSubstr("-cl-std=CL1.2 -DK_NODES=4"));
  EXPECT_THAT(k.status().message(), HasSubstr("CL_BUILD_PROGRAM_FAILURE"));
  EXPECT_THAT(k.status().message(), HasSubstr("undeclared_name")) << "the build log must be included";
  EXPECT_THAT(k.status().message(), HasSubstr("broken.cl:2")) << "#line markers point at the file";
  EXPECT_FALSE(registry->WarmUp().ok());
}

TEST(ProgramRegistryTest, UnknownProgramAndKernelAreNotFound) {
  const Context ctx = MakeContext();
  ASSERT_OK_AND_ASSIGN(auto registry, ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels()}));
  EXPECT_EQ(registry->GetKernel("no_such_program").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(registry->GetKernel("depth_to_vertex", "no_such_kernel", {}).status().code(), StatusCode::kNotFound);
}

TEST(ProgramRegistryTest, DuplicateProgramNamesAreRejected) {
  const Context ctx = MakeContext();
  const auto r = ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), core_cl::EmbeddedKernels()});
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
}

TEST(ProgramRegistryTest, KernelDirOverrideReadsSourcesFromDisk) {
  const Context ctx = MakeContext();
  testing::ScratchDir dir;
  for (const EmbeddedSourcePart& part : core_cl::EmbeddedKernels()[0].parts)
    testing::WriteFile(dir / std::string(part.path), std::string(part.text) + "\n// edited on disk\n");
  ASSERT_OK_AND_ASSIGN(auto registry, ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels()}));
  setenv("HOLOCAP_KERNEL_DIR", dir.path().c_str(), 1);
  const Result<std::string> src = registry->Source("depth_to_vertex");
  unsetenv("HOLOCAP_KERNEL_DIR");
  ASSERT_OK(src.status());
  EXPECT_THAT(*src, HasSubstr("// edited on disk"));
}

}  // namespace
}  // namespace holocap::cl
