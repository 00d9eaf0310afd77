// Depth → vertex on the OpenCL device versus a plain C++ loop, same data, same binary.
#include <benchmark/benchmark.h>

#include <random>

#include "core/check.h"
#include "core/cl/depth_to_vertex.h"
#include "core_cl/core_cl_kernels.h"

namespace holocap {
namespace {

struct Fixture {
  Fixture() {
    auto ctx = cl::Context::Create();
    HOLOCAP_CHECK_OK(ctx.status());
    context = std::move(ctx).value();
    auto reg = cl::ProgramRegistry::Create(context, {core_cl::EmbeddedKernels()});
    HOLOCAP_CHECK_OK(reg.status());
    registry = std::move(reg).value();
    HOLOCAP_CHECK_OK(registry->WarmUp());
    std::mt19937 prng(1);
    std::uniform_int_distribution<int> c(300, 5000);
    depth.counts = Image<uint16_t>(640, 576);
    for (uint16_t& v : depth.counts.pixels()) v = static_cast<uint16_t>(c(prng));
  }
  cl::Context context;
  std::unique_ptr<cl::ProgramRegistry> registry;
  DepthImage depth;
  CameraModel cam = CameraModel::Pinhole(640, 576, 504, 504, 320, 288);
};

void BM_DepthToVertexDevice(benchmark::State& state) {
  Fixture f;
  const size_t n = f.depth.counts.size();
  auto kernel = f.registry->GetKernel("depth_to_vertex");
  auto depth = cl::Buffer<cl_ushort>::Create(f.context, n);
  auto cam = cl::Buffer<cl::CameraParams>::Create(f.context, 1);
  auto vertex = cl::Buffer<cl::Float4>::Create(f.context, n);
  const cl::CameraParams p = cl::MakeCameraParams(f.cam, 0.001);
  HOLOCAP_CHECK_OK(depth->Write(f.context, f.depth.counts.pixels()));
  HOLOCAP_CHECK_OK(cam->Write(f.context, std::span<const cl::CameraParams>(&p, 1)));
  for (auto _ : state) {
    HOLOCAP_CHECK_OK(cl::EnqueueDepthToVertex(f.context, *kernel, *depth, *cam, 640, 576, *vertex));
    HOLOCAP_CHECK_OK(f.context.Finish());
  }
  state.SetItemsProcessed(state.iterations() * n);
}
BENCHMARK(BM_DepthToVertexDevice)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_DepthToVertexHostLoop(benchmark::State& state) {
  Fixture f;
  std::vector<cl::Float4> out(f.depth.counts.size());
  for (auto _ : state) {
    for (int y = 0; y < 576; ++y)
      for (int x = 0; x < 640; ++x) {
        const size_t i = static_cast<size_t>(y) * 640 + x;
        const float z = f.depth.counts.pixels()[i] * 0.001f;
        out[i] = {(x - 320.0f) * z / 504.0f, (y - 288.0f) * z / 504.0f, z, 1.0f};
      }
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * out.size());
}
BENCHMARK(BM_DepthToVertexHostLoop)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace
}  // namespace holocap

BENCHMARK_MAIN();
