// BuildViews throughput: 8 views of 640×576 depth (plus 1280×720 colour) per frame set, every
// kernel of fusion/kernels/build_views.cl, uploads included. Report the median of the repetitions:
//   bench/fusion_views_benchmark --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <cmath>

#include "core/check.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/fusion_kernels.h"

namespace holocap {
namespace {

constexpr int kViews = 8;

struct Fixture {
  Fixture() {
    auto ctx = cl::Context::Create();
    HOLOCAP_CHECK_OK(ctx.status());
    auto reg = cl::ProgramRegistry::Create(*ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels()});
    HOLOCAP_CHECK_OK(reg.status());
    registry = std::move(reg).value();
    HOLOCAP_CHECK_OK(registry->WarmUp());  // compile outside the timed loop
    const CameraModel depth_cam = CameraModel::Pinhole(640, 576, 504, 504, 320, 288);
    const CameraModel color_cam = CameraModel::Pinhole(1280, 720, 605, 605, 640, 360);
    for (int s = 0; s < kViews; ++s) {
      calib::Sensor sensor;
      sensor.id = "bar" + std::to_string(s);
      sensor.depth = depth_cam;
      sensor.color = color_cam;
      sensor.color_T_depth.translation() = Eigen::Vector3d(-0.032, 0.002, 0.004);
      rig.sensors.push_back(sensor);
      // A smooth body-like surface (a wide bump on a back wall) with a hole pattern.
      capture::Frame frame;
      frame.sensor_index = s;
      frame.depth = DepthImage{Image<uint16_t>(640, 576), 0.001};
      for (int y = 0; y < 576; ++y)
        for (int x = 0; x < 640; ++x) {
          const double r2 = ((x - 320.0) * (x - 320.0) + (y - 288.0) * (y - 288.0)) / (200.0 * 200.0);
          const double z = r2 < 1 ? 2.0 - 0.4 * std::sqrt(1 - r2) : 3.0 + 0.001 * (x + s);
          frame.depth.counts.at(x, y) = (x * 7 + y * 3) % 97 == 0 ? 0 : static_cast<uint16_t>(z * 1000);
        }
      frame.color = ColorImage(1280, 720);
      for (int y = 0; y < 720; ++y)
        for (int x = 0; x < 1280; ++x)
          frame.color.at(x, y) = {static_cast<uint8_t>(x), static_cast<uint8_t>(y), static_cast<uint8_t>(x ^ y)};
      set.frames.push_back(std::move(frame));
    }
  }
  std::unique_ptr<cl::ProgramRegistry> registry;
  calib::Rig rig;
  capture::FrameSet set;
};

void BM_BuildViews8x640x576(benchmark::State& state) {
  Fixture f;
  fusion::DeviceViews views;
  HOLOCAP_CHECK_OK(fusion::BuildViews(*f.registry, f.set, f.rig, {}, &views));  // allocate buffers
  HOLOCAP_CHECK_OK(f.registry->context().Finish());
  for (auto _ : state) {
    HOLOCAP_CHECK_OK(fusion::BuildViews(*f.registry, f.set, f.rig, {}, &views));
    HOLOCAP_CHECK_OK(f.registry->context().Finish());  // time the work, not the enqueue
  }
  state.SetItemsProcessed(state.iterations() * kViews * 640 * 576);
  state.counters["views"] = kViews;
}
BENCHMARK(BM_BuildViews8x640x576)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace holocap

BENCHMARK_MAIN();
