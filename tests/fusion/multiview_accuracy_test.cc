// Mesh accuracy of 8-view integration (issue #4's target): a simulated static subject seen by the
// full studio8 rig, fused at 5 mm voxels (μ = 25 mm) through the production path
// (BuildViews → VolumeIntegrator → ExtractMesh), compared with the subject's exact ground-truth
// surface by core/surface_metrics (points sampled on the output mesh → GT triangles).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "capture/simulator/studio8_rig.h"
#include "capture/simulator/studio_simulator.h"
#include "capture/simulator/subject.h"
#include "core/surface_metrics.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/extract_mesh.h"
#include "fusion/fusion_kernels.h"
#include "fusion/integrate_volume.h"
#include "fusion/tsdf_volume.h"
#include "support/test_env.h"

namespace holocap::fusion {
namespace {

struct Fused {
  SurfaceMetrics metrics;
  int views = 0;
  int bricks = 0;
};

// Simulates frame 0 of the armadillo scan (a real 3-D scan, placed on the stage at human size)
// with the full studio8 rig, fuses all views and scores the marching-cubes mesh.
Fused FuseArmadillo(cl::ProgramRegistry& registry, bool sensor_noise,
                    int allocation_stride = IntegrateOptions{}.allocation_stride) {
  Fused out;
  const std::string spec = "mesh:" + (testing::SharedDataDir() / "3d-assets/scans/armadillo.obj").string() + ":rigid";
  auto subject = capture::MakeSubject(spec, testing::SourceDir());
  EXPECT_OK(subject.status());
  if (!subject.ok()) return out;
  capture::StudioSimulatorOptions sim_options;
  sim_options.sensor.enabled = sensor_noise;
  sim_options.render_floor = false;
  sim_options.render_color = false;
  auto sim = capture::StudioSimulator::Create(capture::MakeStudio8Rig(), std::move(subject).value(), sim_options);
  EXPECT_OK(sim.status());
  if (!sim.ok()) return out;
  auto frame = (*sim)->Render(0);
  EXPECT_OK(frame.status());
  if (!frame.ok()) return out;

  DeviceViews views;
  EXPECT_OK(BuildViews(registry, frame->frame_set, (*sim)->rig(), {}, &views));
  out.views = static_cast<int>(views.views.size());
  auto volume = TsdfVolume::Create(registry, {.voxel_m = 0.005f, .truncation_m = 0.025f, .max_bricks = 32768});
  EXPECT_OK(volume.status());
  if (!volume.ok()) return out;
  auto integrator = VolumeIntegrator::Create(registry, *volume);
  EXPECT_OK(integrator.status());
  if (!integrator.ok()) return out;
  IntegrateReport report;
  EXPECT_OK(integrator->Integrate(views, {.allocation_stride = allocation_stride}, &*volume, &report));
  EXPECT_EQ(report.dropped_bricks, 0);
  out.bricks = report.bricks_in_use;
  auto mesh = ExtractMesh(registry, *volume, {.normals = false, .colors = false});
  EXPECT_OK(mesh.status());
  if (!mesh.ok()) return out;
  auto d = ComputeSurfaceDistances(*mesh, frame->ground_truth, {.num_samples = 40000});
  EXPECT_OK(d.status());
  if (d.ok()) out.metrics = SummarizeSurfaceDistances(*d);
  return out;
}

void Print(const char* label, const Fused& f) {
  std::printf("%s: %d bricks, accuracy mean %.3f mm, median %.3f mm, p95 %.3f mm, p99.9 %.2f mm, max %.2f mm; "
              "completeness %.2f %% within 5 mm\n",
              label, f.bricks, f.metrics.accuracy_mean_mm, f.metrics.accuracy_median_mm, f.metrics.accuracy_p95_mm,
              f.metrics.accuracy_p999_mm, f.metrics.accuracy_max_mm, 100.0 * f.metrics.completeness_5mm);
}

class MultiViewAccuracyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  std::unique_ptr<cl::ProgramRegistry> registry_;
};

// Noise-free sensors: the error is the fusion's own (projective TSDF, trilinear zero crossing,
// marching cubes at 5 mm). Target: mean ≤ 1 mm, p95 ≤ 2.5 mm (measured 0.65 / 1.92 mm). About 5 % of
// the GT surface (the soles, deep folds) is seen by no sensor, so completeness is bounded at 90 %
// (measured 94.8 %).
TEST_F(MultiViewAccuracyTest, NoiseFreeEightViewsAtFiveMillimetres) {
  const Fused f = FuseArmadillo(*registry_, /*sensor_noise=*/false);
  ASSERT_EQ(f.views, 8);
  Print("noise-free", f);
  EXPECT_LE(f.metrics.accuracy_mean_mm, 1.0);
  EXPECT_LE(f.metrics.accuracy_p95_mm, 2.5);
  EXPECT_GE(f.metrics.completeness_5mm, 0.90);
}

// The default sensor model (axial noise 1.5 mm at 1 m, growing with depth², flying pixels at depth
// edges, dropouts, an incidence cut-off): the figures are reported; the bounds only catch a
// regression (about twice what was measured when this test was written: mean 0.87 mm, p95 2.42 mm,
// completeness 92.5 %).
TEST_F(MultiViewAccuracyTest, DefaultSensorNoiseEightViewsAtFiveMillimetres) {
  const Fused f = FuseArmadillo(*registry_, /*sensor_noise=*/true);
  ASSERT_EQ(f.views, 8);
  Print("default noise", f);
  EXPECT_LE(f.metrics.accuracy_mean_mm, 2.0);
  EXPECT_LE(f.metrics.accuracy_p95_mm, 5.0);
  EXPECT_GE(f.metrics.completeness_5mm, 0.85);
}

// The default allocation walks the bands of every second pixel (IntegrateOptions::allocation_stride
// 2). A brick only odd pixels' bands cross is then left out; this checks that what it gives up is
// bricks, not surface: against every pixel's walk, at most 15 % fewer bricks, completeness within
// 0.2 points, accuracy within 0.03 mm (mean) / 0.06 mm (p95) and p99.9 within 1 mm (the 40 000
// samples alone move p95 by ~0.02 mm between runs). Measured when written (two runs): 8 390 vs
// 7 486 bricks, completeness 92.55 vs 92.54 %, mean 0.865 / 0.866 vs 0.869 / 0.869 mm, p95 2.427 /
// 2.421 vs 2.386 / 2.397 mm, p99.9 8.10 / 7.58 vs 8.09 / 7.98 mm.
TEST_F(MultiViewAccuracyTest, StridedAllocationKeepsTheSurfaceOfEveryPixelsWalk) {
  const Fused every = FuseArmadillo(*registry_, /*sensor_noise=*/true, /*allocation_stride=*/1);
  const Fused strided = FuseArmadillo(*registry_, /*sensor_noise=*/true, /*allocation_stride=*/2);
  Print("every pixel", every);
  Print("every 2nd pixel", strided);
  EXPECT_LT(strided.bricks, every.bricks);
  EXPECT_GE(strided.bricks, 0.85 * every.bricks);
  EXPECT_GE(strided.metrics.completeness_5mm, every.metrics.completeness_5mm - 0.002);
  EXPECT_LE(std::abs(strided.metrics.accuracy_mean_mm - every.metrics.accuracy_mean_mm), 0.03);
  EXPECT_LE(std::abs(strided.metrics.accuracy_p95_mm - every.metrics.accuracy_p95_mm), 0.06);
  EXPECT_LE(strided.metrics.accuracy_p999_mm, every.metrics.accuracy_p999_mm + 1.0);
}

}  // namespace
}  // namespace holocap::fusion
