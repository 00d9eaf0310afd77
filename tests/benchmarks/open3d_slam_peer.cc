// The peer of `holocap scan` for issue #4's 7-Scenes ATE target: Open3D 0.16's own dense
// frame-to-model tracker (t::pipelines::slam::Model: VoxelBlockGrid TSDF, raycast, multi-scale
// point-to-plane odometry against the raycast), run on the same 7-Scenes folder with the same
// voxel size and truncation, starting from the same pose (the reference pose of frame 0, as
// `holocap sequence import` gives `holocap scan`). Writes a TUM trajectory with the timestamps
// `holocap sequence import --from 7scenes` assigns (frame / 30 s), so both trajectories are scored
// by the same `holocap eval --trajectory` (docs/benchmarks.md, "scan").
//
//   build/bench/open3d_slam_peer ../shared/data/7scenes-redkitchen /tmp/o3d-trajectory.txt [FRAMES]
//   build/bin/holocap eval --sequence /tmp/7s --trajectory /tmp/o3d-trajectory.txt
//
// Not a test: a measurement tool, built only when Open3D is found.
#include <fmt/format.h>
#include <open3d/Open3D.h>

#include <Eigen/Geometry>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <vector>

#include "core/se3.h"
#include <string>

namespace {

namespace o3c = open3d::core;
namespace o3g = open3d::t::geometry;
namespace slam = open3d::t::pipelines::slam;
namespace odo = open3d::t::pipelines::odometry;

constexpr float kVoxel = 0.005f;      // scan.yaml fusion.voxel_m
constexpr float kTruncMult = 5.0f;    // 25 mm, scan.yaml fusion.truncation_m
constexpr float kDepthMax = 4.0f;     // 7-Scenes' valid depth here is 0.8–3.6 m
constexpr float kDepthDiff = 0.07f;   // Open3D's default association gate
constexpr int kBlockCount = 120000;   // 8³ blocks; the map grows past it if needed

Eigen::Matrix4d ReadPose(const std::filesystem::path& p) {
  std::ifstream in(p);
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) in >> m(r, c);
  if (!in) throw std::runtime_error("cannot read 16 numbers from " + p.string());
  // 7-Scenes rotations are orthonormal to ~1e-4 only: project onto SO(3), as the importer does.
  m.topLeftCorner<3, 3>() = holocap::NearestRotation(m.topLeftCorner<3, 3>());
  m.row(3) << 0, 0, 0, 1;
  return m;
}

o3c::Tensor ToTensor(const Eigen::Matrix4d& m) {
  std::vector<double> v(16);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) v[r * 4 + c] = m(r, c);
  return o3c::Tensor(v, {4, 4}, o3c::Float64);
}

Eigen::Matrix4d FromTensor(const o3c::Tensor& t) {
  const o3c::Tensor d = t.To(o3c::Device("CPU:0"), o3c::Float64).Contiguous();
  const double* p = d.GetDataPtr<double>();
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = p[r * 4 + c];
  return m;
}

// Model::TrackFrameToModel's multi-scale point-to-plane odometry (3 levels, 6/3/1 iterations coarse
// to fine, association gate kDepthDiff, Huber δ 0.05), composed from Open3D's public steps. The
// packaged build cannot run the pipeline itself: its RGBDOdometryMultiScale bilateral-filters the
// float depth, which Debian's CPU build does not implement ("FilterBilateral with data type Float32
// on device CPU:0 is not implemented"), so the raycast depth's normals are taken unfiltered.
// Returns source (input) → target (raycast) as a 4×4 Float64 tensor.
o3c::Tensor TrackPointToPlane(const o3g::Image& source_depth_raw, const o3g::Image& target_depth, const o3c::Tensor& K) {
  constexpr int kLevels = 3;
  const int iterations[kLevels] = {6, 3, 1};  // coarse → fine
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::vector<o3g::Image> src(kLevels), dst(kLevels);
  src[0] = source_depth_raw.ClipTransform(1000.0f, 0.0f, kDepthMax, nan);
  dst[0] = target_depth.ClipTransform(1000.0f, 0.0f, kDepthMax, nan);
  std::vector<o3c::Tensor> intr(kLevels);
  intr[0] = K.Clone();
  for (int l = 1; l < kLevels; ++l) {
    src[l] = src[l - 1].PyrDownDepth(kDepthDiff * 2, nan);
    dst[l] = dst[l - 1].PyrDownDepth(kDepthDiff * 2, nan);
    o3c::Tensor k = intr[l - 1].Clone() / 2.0;
    k[2][2] = 1.0;
    intr[l] = k;
  }
  o3c::Tensor trans = o3c::Tensor::Eye(4, o3c::Float64, o3c::Device("CPU:0"));
  for (int l = kLevels - 1; l >= 0; --l) {
    o3g::Image sv = src[l].CreateVertexMap(intr[l], nan);
    o3g::Image tv = dst[l].CreateVertexMap(intr[l], nan);
    o3g::Image tn = tv.CreateNormalMap(nan);
    for (int it = 0; it < iterations[kLevels - 1 - l]; ++it) {
      const odo::OdometryResult r = odo::ComputeOdometryResultPointToPlane(
          sv.AsTensor(), tv.AsTensor(), tn.AsTensor(), intr[l], trans, kDepthDiff, 0.05f);
      trans = r.transformation_.Matmul(trans);
    }
  }
  return trans;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s 7SCENES_DIR OUT_TRAJECTORY.txt [FRAMES]\n", argv[0]);
    return 2;
  }
  const std::filesystem::path dir = argv[1];
  const std::string out_path = argv[2];
  const int frames = argc > 3 ? std::stoi(argv[3]) : 600;
  const o3c::Device cpu("CPU:0");
  const o3c::Tensor K(std::vector<double>{585, 0, 320, 0, 585, 240, 0, 0, 1}, {3, 3}, o3c::Float64);
  auto frame_path = [&](int i, const char* what) {
    return dir / "frames" / fmt::format("frame-{:06d}.{}", i, what);
  };
  try {
    Eigen::Matrix4d pose = ReadPose(frame_path(0, "pose.txt"));
    slam::Model model(kVoxel, 8, kBlockCount, ToTensor(pose), cpu);
    slam::Frame input(480, 640, K, cpu), raycast(480, 640, K, cpu);
    std::ofstream out(out_path);
    if (!out) throw std::runtime_error("cannot write " + out_path);
    out << "# timestamp tx ty tz qx qy qz qw\n";
    double track_ms = 0;
    for (int i = 0; i < frames; ++i) {
      o3g::Image depth;
      const std::string dp = frame_path(i, "depth.png").string();
      if (!open3d::t::io::ReadImage(dp, depth)) throw std::runtime_error("cannot read " + dp);
      // 65535 marks invalid pixels in 7-Scenes (docs/sequence-format.md): treat as no depth.
      o3c::Tensor d = depth.AsTensor();
      d.SetItem(o3c::TensorKey::IndexTensor(d.Eq(o3c::Tensor::Init<uint16_t>(65535))), o3c::Tensor::Init<uint16_t>(0));
      input.SetDataFromImage("depth", o3g::Image(d));
      // Model::Integrate needs a colour image; point-to-plane tracking does not read it.
      o3g::Image color;
      const std::string cp = frame_path(i, "color.jpg").string();
      if (!open3d::t::io::ReadImage(cp, color)) throw std::runtime_error("cannot read " + cp);
      input.SetDataFromImage("color", color);
      if (i > 0) {
        const auto t0 = std::chrono::steady_clock::now();
        model.SynthesizeModelFrame(raycast, 1000.0f, 0.1f, kDepthMax, kTruncMult, false);
        const o3c::Tensor T = TrackPointToPlane(input.GetDataAsImage("depth"), raycast.GetDataAsImage("depth"), K);
        track_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        pose = pose * FromTensor(T);
        model.UpdateFramePose(i, ToTensor(pose));
      }
      model.Integrate(input, 1000.0f, kDepthMax, kTruncMult);
      const Eigen::Quaterniond q(pose.topLeftCorner<3, 3>());
      out << fmt::format("{} {:.9f} {:.9f} {:.9f} {:.12f} {:.12f} {:.12f} {:.12f}\n", i / 30.0, pose(0, 3), pose(1, 3),
                         pose(2, 3), q.x(), q.y(), q.z(), q.w());
      if ((i + 1) % 100 == 0) std::fprintf(stderr, "open3d: %d/%d frames\n", i + 1, frames);
    }
    std::fprintf(stderr, "open3d: %d frames, tracking %.1f ms per frame (raycast + odometry)\n", frames,
                 track_ms / std::max(1, frames - 1));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "open3d_slam_peer: %s\n", e.what());
    return 1;
  }
  return 0;
}
