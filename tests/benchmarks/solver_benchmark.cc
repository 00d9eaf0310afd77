// Raycast at 640×480 and one AlignRigid (3 levels, 10/5/4 iterations, ICP + photometric) on an
// analytic textured scene: spheres in a room corner sampled into a 1 cm TSDF (TsdfVolume::Upload),
// the live frame rendered 2 cm / 2° away and run through BuildViews. Kernels are built by WarmUp()
// outside the timed loops; each iteration ends with the queue's Finish().
//
// The learned correspondence source's stages (issue #11) with the shipped model
// (configs/models/corr.bin) on a data-cloud-sized surface (136k oriented points of a bumpy 1.7 m
// capsule, about what 8 views of a person give at stride 2): the data side's resampling +
// descriptors + embedding on the host and with the device kernels, and one embedding-space match.
#include <benchmark/benchmark.h>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>

#include "core/check.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "fusion/raycast.h"
#include "reference/analytic_tsdf.h"
#include "solver/align_rigid.h"
#include "solver/learned_correspondence_source.h"
#include "solver/learned_embedding_device.h"
#include "solver/solver_kernels.h"

namespace holocap {
namespace {

double SceneSdf(const Eigen::Vector3d& p) {
  double d = std::min({0.6 - p.y(), 1.0 - p.z(), p.x() + 0.9});
  d = std::min(d, reference::SphereSdf(p, {-0.2, 0.35, 0.5}, 0.25));
  d = std::min(d, reference::SphereSdf(p, {0.35, 0.4, 0.6}, 0.2));
  return std::min(d, reference::SphereSdf(p, {0.1, -0.15, 0.8}, 0.15));
}
Eigen::Vector3d SceneColor(const Eigen::Vector3d& p) {
  const double a = std::sin(2 * std::numbers::pi * p.x() / 0.21) * std::cos(2 * std::numbers::pi * p.y() / 0.17);
  return {128 + 80 * a, 128 - 40 * a, 120 + 30 * std::sin(40 * p.z())};
}

Transform LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d(0, -1, 0)).normalized();
  Transform t = Transform::Identity();
  t.linear() << x, z.cross(x), z;
  t.translation() = eye;
  return t;
}

struct Fixture {
  Fixture() {
    auto ctx = cl::Context::Create();
    HOLOCAP_CHECK_OK(ctx.status());
    auto reg = cl::ProgramRegistry::Create(*ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(),
                                                  solver::EmbeddedKernels()});
    HOLOCAP_CHECK_OK(reg.status());
    registry = std::move(reg).value();
    HOLOCAP_CHECK_OK(registry->WarmUp());
    auto vol = fusion::TsdfVolume::Create(*registry, {.voxel_m = 0.01f, .truncation_m = 0.04f, .max_bricks = 16384});
    HOLOCAP_CHECK_OK(vol.status());
    volume = std::move(vol).value();
    HOLOCAP_CHECK_OK(volume.Upload(reference::SampleSdf(SceneSdf, SceneColor, {-1.0, -0.9, -0.6}, {1.3, 0.7, 1.1},
                                                        0.01, 0.04)));
    pose_a = LookAt({0.55, -0.45, -0.55}, {-0.1, 0.25, 0.6});
    Transform delta = Transform::Identity();
    delta.linear() = Eigen::AngleAxisd(2.0 * std::numbers::pi / 180, Eigen::Vector3d(0.2, 1, 0.1).normalized()).toRotationMatrix();
    delta.translation() = Eigen::Vector3d(0.02, -0.01, 0.01);
    pose_b = pose_a * delta;
    // Live frame at B: sphere-traced analytic depth (0.1 mm counts) and colour.
    capture::Frame frame;
    frame.depth.unit_m = 1e-4;
    frame.depth.counts = Image<uint16_t>(camera.width, camera.height);
    frame.color = ColorImage(camera.width, camera.height);
    for (int y = 0; y < camera.height; ++y)
      for (int x = 0; x < camera.width; ++x) {
        const Eigen::Vector3d dn = Eigen::Vector3d((x - camera.cx) / camera.fx, (y - camera.cy) / camera.fy, 1).normalized();
        const Eigen::Vector3d o = pose_b.translation(), d = pose_b.linear() * dn;
        double t = 0.1;
        for (int i = 0; i < 200 && t < 5.0; ++i) {
          const double s = SceneSdf(o + t * d);
          if (s < 1e-6) break;
          t += s;
        }
        if (t >= 5.0) continue;
        frame.depth.counts.at(x, y) = static_cast<uint16_t>(std::lround(t * dn.z() / 1e-4));
        const Eigen::Vector3d c = SceneColor(o + t * d);
        frame.color.at(x, y) = {static_cast<uint8_t>(std::clamp(c.x(), 0.0, 255.0)),
                                static_cast<uint8_t>(std::clamp(c.y(), 0.0, 255.0)),
                                static_cast<uint8_t>(std::clamp(c.z(), 0.0, 255.0))};
      }
    calib::Sensor sensor;
    sensor.id = "cam0";
    sensor.depth = sensor.color = camera;
    sensor.min_depth_m = 0.1;
    sensor.max_depth_m = 6.0;
    rig = calib::Rig{{sensor}};
    set.frames = {frame};
    HOLOCAP_CHECK_OK(fusion::BuildViews(*registry, set, rig, {}, &views));
  }
  std::unique_ptr<cl::ProgramRegistry> registry;
  fusion::TsdfVolume volume;
  CameraModel camera = CameraModel::Pinhole(640, 480, 525.0, 525.0, 319.5, 239.5);
  Transform pose_a, pose_b;
  calib::Rig rig;
  capture::FrameSet set;
  fusion::DeviceViews views;
};

void BM_Raycast640x480(benchmark::State& state) {
  Fixture f;
  fusion::RaycastMaps maps;
  HOLOCAP_CHECK_OK(fusion::Raycast(*f.registry, f.volume, f.views.views[0].levels[0].camera, f.pose_a, {}, &maps));
  HOLOCAP_CHECK_OK(f.registry->context().Finish());
  for (auto _ : state) {
    HOLOCAP_CHECK_OK(fusion::Raycast(*f.registry, f.volume, f.views.views[0].levels[0].camera, f.pose_a, {}, &maps));
    HOLOCAP_CHECK_OK(f.registry->context().Finish());
  }
  state.SetItemsProcessed(state.iterations() * 640 * 480);
}
BENCHMARK(BM_Raycast640x480)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_RaycastPyramid640x480(benchmark::State& state) {
  Fixture f;
  fusion::RaycastMaps maps;
  std::array<fusion::RaycastMaps, fusion::kPyramidLevels> pyramid;
  HOLOCAP_CHECK_OK(fusion::Raycast(*f.registry, f.volume, f.views.views[0].levels[0].camera, f.pose_a, {}, &maps));
  HOLOCAP_CHECK_OK(fusion::BuildRaycastPyramid(*f.registry, maps, {}, &pyramid));
  HOLOCAP_CHECK_OK(f.registry->context().Finish());
  for (auto _ : state) {
    HOLOCAP_CHECK_OK(fusion::BuildRaycastPyramid(*f.registry, maps, {}, &pyramid));
    HOLOCAP_CHECK_OK(f.registry->context().Finish());
  }
}
BENCHMARK(BM_RaycastPyramid640x480)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_AlignRigid3Levels640x480(benchmark::State& state) {
  Fixture f;
  fusion::RaycastMaps maps;
  std::array<fusion::RaycastMaps, fusion::kPyramidLevels> pyramid;
  HOLOCAP_CHECK_OK(fusion::Raycast(*f.registry, f.volume, f.views.views[0].levels[0].camera, f.pose_a, {}, &maps));
  HOLOCAP_CHECK_OK(fusion::BuildRaycastPyramid(*f.registry, maps, {}, &pyramid));
  solver::AlignRigidOptions options;
  options.convergence_eps = 0.0f;  // always run all 4 + 5 + 10 iterations
  solver::AlignRigidReport report;
  Transform estimate = f.pose_a;
  HOLOCAP_CHECK_OK(solver::AlignRigid(*f.registry, f.views.views[0].levels, pyramid, options, &estimate, &report));
  HOLOCAP_CHECK(report.state == solver::TrackingState::kOk);
  for (auto _ : state) {
    estimate = f.pose_a;
    HOLOCAP_CHECK_OK(solver::AlignRigid(*f.registry, f.views.views[0].levels, pyramid, options, &estimate, &report));
    HOLOCAP_CHECK_OK(f.registry->context().Finish());
  }
  state.counters["t_err_mm"] = TranslationDistance(estimate, f.pose_b) * 1e3;
  state.counters["r_err_deg"] = RotationAngleBetween(estimate, f.pose_b) * 180 / std::numbers::pi;
}
BENCHMARK(BM_AlignRigid3Levels640x480)->Unit(benchmark::kMillisecond)->UseRealTime();

// A bumpy capsule (radius 0.15 m, height 1.7 m) sampled every ~5.5 mm: 136k points with normals.
struct LearnedFixture {
  LearnedFixture() {
    auto m = solver::LoadLearnedEmbeddingModel(solver::DefaultLearnedModelPath());
    HOLOCAP_CHECK_OK(m.status());
    model = std::move(m).value();
    auto ctx = cl::Context::Create();
    HOLOCAP_CHECK_OK(ctx.status());
    auto reg = cl::ProgramRegistry::Create(*ctx, {core_cl::EmbeddedKernels(), solver::EmbeddedKernels()});
    HOLOCAP_CHECK_OK(reg.status());
    registry = std::move(reg).value();
    HOLOCAP_CHECK_OK(registry->WarmUp());
    for (int i = 0; i < 310; ++i) {
      const double y = 1.7 * i / 309.0;
      for (int j = 0; j < 440; ++j) {
        const double a = 2 * std::numbers::pi * j / 440.0;
        const double r = 0.15 + 0.02 * std::sin(9 * a) * std::cos(11 * y) + 0.01 * std::sin(23 * y + 3 * a);
        const Eigen::Vector3d n(std::cos(a), 0.1 * std::sin(11 * y), std::sin(a));
        points.push_back(Eigen::Vector3f(r * std::cos(a), y, r * std::sin(a)));
        normals.push_back(n.normalized().cast<float>());
      }
    }
  }
  std::unique_ptr<cl::ProgramRegistry> registry;
  solver::LearnedEmbeddingModel model;
  std::vector<Eigen::Vector3f> points, normals;
};
LearnedFixture& Learned() {
  static LearnedFixture f;
  return f;
}

void BM_LearnedEmbedHost(benchmark::State& state) {
  LearnedFixture& f = Learned();
  size_t samples = 0;
  for (auto _ : state) {
    const solver::EmbeddedSamples e = solver::EmbedSurface(f.model, f.points, f.normals);
    samples = e.samples.points.size();
    benchmark::DoNotOptimize(e.embedding.data());
  }
  state.counters["samples"] = static_cast<double>(samples);
}
BENCHMARK(BM_LearnedEmbedHost)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_LearnedEmbedDevice(benchmark::State& state) {
  LearnedFixture& f = Learned();
  size_t samples = 0;
  for (auto _ : state) {
    const solver::OrientedSamples s = solver::VoxelSample(f.points, f.normals, f.model.features.voxel_m);
    Eigen::MatrixXf embedding;
    HOLOCAP_CHECK_OK(solver::EmbedSamplesOnDevice(*f.registry, f.model, s, nullptr, &embedding));
    samples = s.points.size();
    benchmark::DoNotOptimize(embedding.data());
  }
  state.counters["samples"] = static_cast<double>(samples);
}
BENCHMARK(BM_LearnedEmbedDevice)->Unit(benchmark::kMillisecond)->UseRealTime();

// Key = the same surface's samples moved 3 cm (the predicted positions), data = the samples.
void BM_LearnedMatch(benchmark::State& state) {
  LearnedFixture& f = Learned();
  static const solver::EmbeddedSamples e = solver::EmbedSurface(f.model, f.points, f.normals);
  std::vector<Eigen::Vector3f> moved = e.samples.points;
  for (Eigen::Vector3f& p : moved) p += Eigen::Vector3f(0.03f, 0, 0);
  std::vector<solver::LearnedMatch> matches;
  for (auto _ : state) {
    solver::MatchEmbeddings(moved, e.samples.normals, e.embedding, e.samples.points, e.samples.normals, e.embedding, {},
                            &matches);
    benchmark::DoNotOptimize(matches.data());
  }
  state.counters["samples"] = static_cast<double>(e.samples.points.size());
  state.counters["matches"] = static_cast<double>(matches.size());
}
BENCHMARK(BM_LearnedMatch)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace holocap

BENCHMARK_MAIN();
