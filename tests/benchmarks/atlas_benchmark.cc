// The per-triangle atlas (atlas/atlas_baker.h) on a realistic output mesh: CesiumMan frame 0 seen
// by the small studio8 rig (default sensor noise), fused at 5 mm (BuildViews → VolumeIntegrator →
// ExtractMesh), simplified with OpenMesh to 50k / 100k triangles, then baked from the 8 views.
// Issue #7's target: ≤ 50 ms per frame for 50k triangles on 2 CPU cores (PoCL). The time covers
// the mesh upload, both kernels and the atlas read-back; PNG encoding is the writer's.
// BM_PhotometricRefine times the refinement that runs before it on the unsimplified mesh.
//   build/bench/atlas_benchmark --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
// (process_time: the CPU time of all threads, PoCL's included; the wall time is what the target
// is about.)
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <memory>

#include "atlas/atlas_baker.h"
#include "atlas/atlas_kernels.h"
#include "atlas/photometric_refine.h"
#include "atlas/simplify_mesh.h"
#include "capture/simulator/studio8_rig.h"
#include "capture/simulator/studio_simulator.h"
#include "capture/simulator/subject.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/extract_mesh.h"
#include "fusion/fusion_kernels.h"
#include "fusion/integrate_volume.h"
#include "fusion/tsdf_volume.h"

namespace holocap {
namespace {

struct Scene {
  std::unique_ptr<cl::ProgramRegistry> registry;
  std::unique_ptr<capture::StudioSimulator> sim;
  fusion::DeviceViews views;
  TriangleMesh fused;
};

#define BENCH_CHECK(expr)                                                       \
  do {                                                                          \
    if (Status s_ = (expr); !s_.ok()) {                                         \
      std::fprintf(stderr, "atlas_benchmark: %s: %s\n", #expr, s_.ToString().c_str()); \
      std::exit(1);                                                             \
    }                                                                           \
  } while (0)

Scene& GetScene() {
  static Scene* scene = [] {
    auto* s = new Scene;
    auto ctx = cl::Context::Create();
    BENCH_CHECK(ctx.status());
    auto reg = cl::ProgramRegistry::Create(*ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(),
                                                  atlas::EmbeddedKernels()});
    BENCH_CHECK(reg.status());
    s->registry = std::move(reg).value();
    auto subject = capture::MakeSubject("cesiumman", HOLOCAP_SOURCE_DIR);
    BENCH_CHECK(subject.status());
    capture::StudioSimulatorOptions o;
    o.render_floor = false;
    auto sim = capture::StudioSimulator::Create(capture::MakeStudio8Rig(capture::Studio8Size::kSmall),
                                                std::move(subject).value(), o);
    BENCH_CHECK(sim.status());
    s->sim = std::move(sim).value();
    auto frame = s->sim->Render(0);
    BENCH_CHECK(frame.status());
    BENCH_CHECK(fusion::BuildViews(*s->registry, frame->frame_set, s->sim->rig(), {}, &s->views));
    auto volume = fusion::TsdfVolume::Create(*s->registry, {.voxel_m = 0.005f, .truncation_m = 0.025f, .max_bricks = 32768});
    BENCH_CHECK(volume.status());
    auto integrator = fusion::VolumeIntegrator::Create(*s->registry, *volume);
    BENCH_CHECK(integrator.status());
    fusion::IntegrateReport report;
    BENCH_CHECK(integrator->Integrate(s->views, {}, &*volume, &report));
    auto mesh = fusion::ExtractMesh(*s->registry, *volume, {});
    BENCH_CHECK(mesh.status());
    s->fused = std::move(mesh).value();
    return s;
  }();
  return *scene;
}

void BM_BakeAtlas(benchmark::State& state) {
  Scene& s = GetScene();
  TriangleMesh mesh = s.fused;
  BENCH_CHECK(atlas::SimplifyMesh(state.range(0), &mesh));
  atlas::AtlasOptions ao;
  ao.min_relative_weight = static_cast<float>(state.range(1)) / 100.0f;  // 5: the default 0.05
  auto baker = atlas::AtlasBaker::Create(*s.registry, ao);
  BENCH_CHECK(baker.status());
  TriangleMesh out = mesh;
  BENCH_CHECK(baker->Bake(s.views, s.sim->rig(), &out));  // warm-up: buffers, kernels compiled
  double upload = 0, bake = 0;
  for (auto _ : state) {
    out.corner_uvs.clear();
    atlas::AtlasTimings t;
    BENCH_CHECK(baker->Bake(s.views, s.sim->rig(), &out, &t));
    upload += t.upload_ms;
    bake += t.bake_ms;
    benchmark::DoNotOptimize(out.texture.data());
  }
  state.counters["upload_ms"] = upload / state.iterations();
  state.counters["bake_ms"] = bake / state.iterations();
  state.counters["triangles"] = static_cast<double>(mesh.triangles.size());
  state.counters["atlas_w"] = out.texture.width();
  state.counters["atlas_h"] = out.texture.height();
}
// Args: triangles, atlas.min_relative_weight × 100.
BENCHMARK(BM_BakeAtlas)->Args({50000, 5})->Args({50000, 0})->Args({100000, 5})->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();

// The photometric refinement (atlas/photometric_refine.h) of the same fused mesh at full resolution
// (the output stage refines before it simplifies); Arg: refine.min_contrast (5: the default; 400:
// every vertex stops after the t = 0 patch, i.e. the cost without the offset search).
void BM_PhotometricRefine(benchmark::State& state) {
  Scene& s = GetScene();
  atlas::RefineOptions ro;
  ro.min_contrast = static_cast<float>(state.range(0));
  auto refiner = atlas::PhotometricRefiner::Create(*s.registry, ro);
  BENCH_CHECK(refiner.status());
  TriangleMesh out = s.fused;
  atlas::RefineReport report;
  BENCH_CHECK(refiner->Refine(s.views, s.sim->rig(), &out, &report));  // warm-up
  for (auto _ : state) {
    out.vertices = s.fused.vertices;
    BENCH_CHECK(refiner->Refine(s.views, s.sim->rig(), &out, &report));
    benchmark::DoNotOptimize(out.vertices.data());
  }
  state.counters["vertices"] = report.vertices;
  state.counters["targets"] = report.targets;
}
BENCHMARK(BM_PhotometricRefine)->Arg(5)->Arg(400)->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();

}  // namespace
}  // namespace holocap

BENCHMARK_MAIN();
