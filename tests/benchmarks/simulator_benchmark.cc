// Studio simulator throughput: frames per second for the 8-bar studio8 rig at its default sizes
// (640x576 depth + 1280x720 colour per bar) with CesiumMan, rendering and sensor model only (no
// disk). Target: >= 10 frames/s on 2 CPU cores (issue 3). Run from the source tree or with
// HOLOCAP_SOURCE_DIR set, e.g.
//   HOLOCAP_SOURCE_DIR=$PWD build/bench/simulator_benchmark --benchmark_repetitions=5
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>

#include "capture/simulator/studio8_rig.h"
#include "capture/simulator/studio_simulator.h"
#include "capture/simulator/subject.h"
#include "core/check.h"

namespace holocap::capture {
namespace {

std::filesystem::path SourceDir() {
  const char* env = std::getenv("HOLOCAP_SOURCE_DIR");
  return env ? std::filesystem::path(env) : std::filesystem::current_path();
}

void BM_SimulateStudio8Frame(benchmark::State& state) {
  auto subject = MakeSubject("cesiumman", SourceDir());
  HOLOCAP_CHECK_OK(subject.status());
  StudioSimulatorOptions options;
  options.threads = static_cast<int>(state.range(0));  // 0: all hardware threads
  options.render_color = state.range(1) != 0;
  auto sim = StudioSimulator::Create(MakeStudio8Rig(), std::move(subject).value(), options);
  HOLOCAP_CHECK_OK(sim.status());
  int64_t frame = 0;
  SimulatedFrame f;
  for (auto _ : state) {
    HOLOCAP_CHECK_OK((*sim)->RenderInto(frame++, &f));
    benchmark::DoNotOptimize(f.frame_set.frames.data());
  }
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
// Args: threads (0 = hardware concurrency), colour on/off.
BENCHMARK(BM_SimulateStudio8Frame)->Args({0, 1})->Args({1, 1})->Args({0, 0})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace holocap::capture

BENCHMARK_MAIN();
