// TSDF integration per view and marching cubes: holocap (OpenCL, fusion/integrate_volume.h and
// fusion/extract_mesh.h) against Open3D 0.16's t::geometry::VoxelBlockGrid on the CPU, same frames,
// same voxel size (5 mm), same truncation (25 mm = 5 voxels), same machine, same binary.
// Data: real 7-Scenes redkitchen depth (640×480, fx = fy = 585, cx = 320, cy = 240, poses
// camera-to-world). Normals for holocap's incidence weight are computed once on the host outside
// the timed loop (Open3D's integration takes none); colour is off on both sides.
//   fusion_benchmark --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>
#include <fmt/format.h>

#include <open3d/Open3D.h>
#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <fstream>

#include <sys/resource.h>

#include "core/check.h"
#include "core/se3.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/extract_mesh.h"
#include "fusion/fusion_kernels.h"
#include "fusion/integrate_volume.h"

namespace holocap {
namespace {

constexpr int kW = 640, kH = 480, kFrames = 10, kStride = 10;
constexpr double kF = 585, kCx = 320, kCy = 240;
constexpr float kVoxel = 0.005f, kTrunc = 0.025f, kDepthMax = 3.0f;
constexpr int kBlocks = 60000;

struct Frame {
  std::vector<uint16_t> depth_mm;  // 0 invalid
  Eigen::Matrix4d world_T_camera;
};

std::filesystem::path DataDir() {
  const char* d = std::getenv("HOLOCAP_SHARED_DATA");
  return std::filesystem::path(d ? d : "/work/shared/data") / "7scenes-redkitchen" / "frames";
}

const std::vector<Frame>& Frames() {
  static const std::vector<Frame> frames = [] {
    std::vector<Frame> out;
    for (int i = 0; i < kFrames; ++i) {
      const auto stem = DataDir() / fmt::format("frame-{:06d}", i * kStride);
      cv::Mat d = cv::imread(stem.string() + ".depth.png", cv::IMREAD_ANYDEPTH);
      HOLOCAP_CHECK_MSG(!d.empty() && d.type() == CV_16U, "cannot read " + stem.string() + ".depth.png");
      Frame f;
      f.depth_mm.resize(kW * kH);
      for (int y = 0; y < kH; ++y)
        for (int x = 0; x < kW; ++x) {
          const uint16_t v = d.at<uint16_t>(y, x);
          f.depth_mm[y * kW + x] = (v == 65535 || v > kDepthMax * 1000) ? 0 : v;
        }
      std::ifstream pose(stem.string() + ".pose.txt");
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) pose >> f.world_T_camera(r, c);
      HOLOCAP_CHECK_MSG(static_cast<bool>(pose), "cannot read " + stem.string() + ".pose.txt");
      // 7-Scenes rotations are orthonormal to ~1e-5 only: project onto SO(3) (both libraries get the same pose).
      f.world_T_camera.topLeftCorner<3, 3>() = NearestRotation(f.world_T_camera.topLeftCorner<3, 3>());
      f.world_T_camera.row(3) << 0, 0, 0, 1;
      out.push_back(std::move(f));
    }
    return out;
  }();
  return frames;
}

// CPU time of the whole process (every PoCL and OpenMP worker thread), milliseconds, reported per
// iteration as "cpu_ms" beside the wall time. On a quiet machine the two ratios agree; under load
// the CPU time also counts threads spinning while they wait for a core, so compare quiet runs.
double ProcessCpuMs() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return (u.ru_utime.tv_sec + u.ru_stime.tv_sec) * 1e3 + (u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-3;
}

// ---------------------------------------------------------------- holocap
struct Holocap {
  Holocap() {
    auto ctx = cl::Context::Create();
    HOLOCAP_CHECK_OK(ctx.status());
    auto reg = cl::ProgramRegistry::Create(*ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels()});
    HOLOCAP_CHECK_OK(reg.status());
    registry = std::move(reg).value();
    HOLOCAP_CHECK_OK(registry->WarmUp());
    for (const Frame& f : Frames()) views.push_back(Upload(f));
    NewVolume();
  }
  void NewVolume() {
    auto v = fusion::TsdfVolume::Create(
        *registry, {.voxel_m = kVoxel, .truncation_m = kTrunc, .max_weight = 128, .max_bricks = kBlocks});
    HOLOCAP_CHECK_OK(v.status());
    volume = std::make_unique<fusion::TsdfVolume>(std::move(v).value());
    HOLOCAP_CHECK_OK(registry->context().Finish());  // the pool's reset is the volume's creation, not integration
    auto in = fusion::VolumeIntegrator::Create(*registry, *volume);
    HOLOCAP_CHECK_OK(in.status());
    integrator = std::make_unique<fusion::VolumeIntegrator>(std::move(in).value());
  }
  fusion::DeviceViews Upload(const Frame& f) {
    const cl::Context& ctx = registry->context();
    fusion::DeviceViews out;
    fusion::DeviceView v;
    v.world_T_depth = Transform(f.world_T_camera);
    fusion::ViewLevel& l = v.levels[0];
    l.width = kW, l.height = kH;
    l.camera = cl::MakeCameraParams(CameraModel::Pinhole(kW, kH, kF, kF, kCx, kCy), 0.001);
    std::vector<float> depth(kW * kH);
    for (int i = 0; i < kW * kH; ++i) depth[i] = f.depth_mm[i] * 0.001f;
    auto P = [&](int x, int y) {
      const float z = depth[y * kW + x];
      return Eigen::Vector3f((x - kCx) * z / kF, (y - kCy) * z / kF, z);
    };
    std::vector<cl::Float4> normal(kW * kH, cl::Float4{0, 0, 0, 0});
    for (int y = 1; y < kH - 1; ++y)
      for (int x = 1; x < kW - 1; ++x) {
        const float c = depth[y * kW + x];
        const float n4[4] = {depth[y * kW + x - 1], depth[y * kW + x + 1], depth[(y - 1) * kW + x], depth[(y + 1) * kW + x]};
        bool ok = c > 0;
        for (float q : n4) ok = ok && q > 0 && std::abs(q - c) < 0.04f;
        if (!ok) continue;
        Eigen::Vector3f n = (P(x + 1, y) - P(x - 1, y)).cross(P(x, y + 1) - P(x, y - 1)).normalized();
        if (n.dot(P(x, y)) > 0) n = -n;
        normal[y * kW + x] = {n.x(), n.y(), n.z(), 1};
      }
    l.camera_buffer = *cl::Buffer<cl::CameraParams>::Create(ctx, 1);
    HOLOCAP_CHECK_OK(l.camera_buffer.Write(ctx, std::span<const cl::CameraParams>(&l.camera, 1)));
    l.depth_m = *cl::Buffer<cl_float>::Create(ctx, kW * kH);
    HOLOCAP_CHECK_OK(l.depth_m.Write(ctx, depth));
    l.normal = *cl::Buffer<cl::Float4>::Create(ctx, kW * kH);
    HOLOCAP_CHECK_OK(l.normal.Write(ctx, normal));
    out.views.push_back(std::move(v));
    return out;
  }
  std::unique_ptr<cl::ProgramRegistry> registry;
  std::vector<fusion::DeviceViews> views;
  std::unique_ptr<fusion::TsdfVolume> volume;
  std::unique_ptr<fusion::VolumeIntegrator> integrator;
};

Holocap& HolocapFixture() {
  static Holocap h;
  return h;
}

void BM_HolocapIntegrateView(benchmark::State& state) {
  Holocap& h = HolocapFixture();
  h.NewVolume();
  int i = 0;
  const double cpu0 = ProcessCpuMs();
  for (auto _ : state) {
    HOLOCAP_CHECK_OK(h.integrator->Integrate(h.views[i++ % kFrames], {}, h.volume.get(), nullptr));
    HOLOCAP_CHECK_OK(h.registry->context().Finish());
  }
  state.counters["cpu_ms"] = (ProcessCpuMs() - cpu0) / state.iterations();
  state.counters["bricks"] = *h.volume->NumBricks();
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_HolocapIntegrateView)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(30);

void BM_HolocapExtractMesh(benchmark::State& state) {
  Holocap& h = HolocapFixture();
  h.NewVolume();
  for (int i = 0; i < kFrames; ++i) HOLOCAP_CHECK_OK(h.integrator->Integrate(h.views[i], {}, h.volume.get(), nullptr));
  HOLOCAP_CHECK_OK(h.registry->context().Finish());  // the last view's voxel pass is not part of the first extraction
  size_t tris = 0;
  const double cpu0 = ProcessCpuMs();
  for (auto _ : state) {
    auto mesh = fusion::ExtractMesh(*h.registry, *h.volume, {.normals = true, .colors = false});
    HOLOCAP_CHECK_OK(mesh.status());
    tris = mesh->triangles.size();
  }
  state.counters["cpu_ms"] = (ProcessCpuMs() - cpu0) / state.iterations();
  state.counters["triangles"] = tris;
  state.counters["bricks"] = *h.volume->NumBricks();
}
BENCHMARK(BM_HolocapExtractMesh)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(10);

// ---------------------------------------------------------------- Open3D
namespace o3c = open3d::core;
namespace o3g = open3d::t::geometry;

struct Open3D {
  Open3D() {
    intrinsic = o3c::Tensor(std::vector<double>{kF, 0, kCx, 0, kF, kCy, 0, 0, 1}, {3, 3}, o3c::Float64);
    for (const Frame& f : Frames()) {
      depth.emplace_back(o3c::Tensor(f.depth_mm, {kH, kW, 1}, o3c::UInt16));
      const Eigen::Matrix4d e = f.world_T_camera.inverse();  // extrinsic: world → camera
      std::vector<double> v(16);
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) v[r * 4 + c] = e(r, c);
      extrinsic.emplace_back(v, o3c::SizeVector{4, 4}, o3c::Float64);
    }
    NewGrid();
  }
  void NewGrid() {
    // libraries.md §2.7: block_resolution 8 and a pre-sized block_count, or ExtractTriangleMesh aborts.
    grid = std::make_unique<o3g::VoxelBlockGrid>(std::vector<std::string>{"tsdf", "weight"},
                                                 std::vector<o3c::Dtype>{o3c::Float32, o3c::Float32},
                                                 std::vector<o3c::SizeVector>{{1}, {1}}, kVoxel, 8, kBlocks,
                                                 o3c::Device("CPU:0"));
  }
  void Integrate(int i) {
    const float mult = kTrunc / kVoxel;  // 5
    o3c::Tensor blocks = grid->GetUniqueBlockCoordinates(depth[i], intrinsic, extrinsic[i], 1000.0f, kDepthMax, mult);
    grid->Integrate(blocks, depth[i], intrinsic, extrinsic[i], 1000.0f, kDepthMax, mult);
  }
  o3c::Tensor intrinsic;
  std::vector<o3g::Image> depth;
  std::vector<o3c::Tensor> extrinsic;
  std::unique_ptr<o3g::VoxelBlockGrid> grid;
};

Open3D& Open3DFixture() {
  static Open3D o;
  return o;
}

void BM_Open3DIntegrateView(benchmark::State& state) {
  Open3D& o = Open3DFixture();
  o.NewGrid();
  int i = 0;
  const double cpu0 = ProcessCpuMs();
  for (auto _ : state) o.Integrate(i++ % kFrames);
  state.counters["cpu_ms"] = (ProcessCpuMs() - cpu0) / state.iterations();
  state.counters["bricks"] = o.grid->GetHashMap().Size();
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_Open3DIntegrateView)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(30);

void BM_Open3DExtractMesh(benchmark::State& state) {
  Open3D& o = Open3DFixture();
  o.NewGrid();
  for (int i = 0; i < kFrames; ++i) o.Integrate(i);
  size_t tris = 0;
  const double cpu0 = ProcessCpuMs();
  for (auto _ : state) {
    o3g::TriangleMesh mesh = o.grid->ExtractTriangleMesh(0.0f);
    tris = mesh.GetTriangleIndices().GetLength();
  }
  state.counters["cpu_ms"] = (ProcessCpuMs() - cpu0) / state.iterations();
  state.counters["triangles"] = tris;
  state.counters["bricks"] = o.grid->GetHashMap().Size();
}
BENCHMARK(BM_Open3DExtractMesh)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(10);

}  // namespace
}  // namespace holocap

BENCHMARK_MAIN();
