// Which of two trajectories do the depth images agree with, frame pair by frame pair? For issue
// #4's 7-Scenes target: the dataset's reference poses come from KinectFusion, not from motion
// capture, so where holocap's trajectory and the reference part, the depth frames themselves are
// the independent judge. For each pair (i, i + step), frame i + step's depth pixels (every 2nd in x
// and y) are moved into frame i by each trajectory's relative pose i_T_j and projected; the mean
// |z_i − z| over the pixels that land on valid depth within 10 cm is that trajectory's residual.
// The same pixels, the same gate, the same intrinsics for both, and no fitting: a pose that is off
// shows as a larger residual (and fewer pixels within the gate).
//
//   build/bench/trajectory_depth_check ../shared/data/7scenes-redkitchen
//       /tmp/7s/groundtruth/trajectory.txt /tmp/7s-scan/trajectory.txt [STEP] [MARGIN_MM] [DEPTH_SCALE]   (one line)
//
// DEPTH_SCALE (default 1) multiplies every depth value first: the residuals under another depth
// calibration, e.g. the one a reference may have been made with.
// Prints every pair where the two residuals differ by more than MARGIN_MM (default 2 mm) and the
// means over all pairs. Trajectories are TUM files whose line k is frame k (as `holocap sequence
// import --from 7scenes` and `holocap scan` write them). Not a test: a measurement tool
// (docs/benchmarks.md, "scan").
#include <fmt/format.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "core/trajectory.h"

namespace {

constexpr double kFx = 585, kFy = 585, kCx = 320, kCy = 240;  // 7-Scenes' nominal depth intrinsics
constexpr double kGateM = 0.10;

struct Residual {
  double mean_mm = 0;
  int pixels = 0;
};

// Frame j's depth moved into frame i by i_T_j, against frame i's depth.
Residual ProjectiveResidual(const cv::Mat& depth_i, const cv::Mat& depth_j, const holocap::Transform& i_T_j,
                            double depth_scale) {
  double sum = 0;
  int n = 0;
  for (int v = 0; v < depth_j.rows; v += 2)
    for (int u = 0; u < depth_j.cols; u += 2) {
      const int zj = depth_j.at<uint16_t>(v, u);
      if (zj == 0 || zj == 65535) continue;
      const double z = depth_scale * zj / 1000.0;
      const Eigen::Vector3d q = i_T_j * Eigen::Vector3d((u - kCx) * z / kFx, (v - kCy) * z / kFy, z);
      if (q.z() <= 0) continue;
      const long ui = std::lround(q.x() * kFx / q.z() + kCx), vi = std::lround(q.y() * kFy / q.z() + kCy);
      if (ui < 0 || vi < 0 || ui >= depth_i.cols || vi >= depth_i.rows) continue;
      const int zi = depth_i.at<uint16_t>(static_cast<int>(vi), static_cast<int>(ui));
      if (zi == 0 || zi == 65535) continue;
      const double d = std::abs(depth_scale * zi / 1000.0 - q.z());
      if (d >= kGateM) continue;
      sum += d;
      ++n;
    }
  return {n > 0 ? 1000.0 * sum / n : 0.0, n};
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s 7SCENES_DIR REFERENCE.txt ESTIMATE.txt [STEP] [MARGIN_MM] [DEPTH_SCALE]\n", argv[0]);
    return 2;
  }
  const std::filesystem::path dir = argv[1];
  const int step = argc > 4 ? std::stoi(argv[4]) : 1;
  const double margin_mm = argc > 5 ? std::stod(argv[5]) : 2.0;
  const double depth_scale = argc > 6 ? std::stod(argv[6]) : 1.0;
  auto ref = holocap::ReadTumTrajectory(argv[2]);
  auto est = holocap::ReadTumTrajectory(argv[3]);
  if (!ref.ok() || !est.ok()) {
    std::fprintf(stderr, "%s\n", (!ref.ok() ? ref.status() : est.status()).ToString().c_str());
    return 1;
  }
  const size_t n = std::min(ref->size(), est->size());
  auto depth = [&](size_t i) {
    const std::filesystem::path p = dir / "frames" / fmt::format("frame-{:06d}.depth.png", i);
    cv::Mat d = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
    if (d.empty() || d.type() != CV_16UC1) {
      std::fprintf(stderr, "%s: not a 16-bit depth PNG\n", p.c_str());
      std::exit(1);
    }
    return d;
  };
  double sum_ref = 0, sum_est = 0;
  int pairs = 0, ref_worse = 0, est_worse = 0;
  std::printf("pair        reference mm (pixels)   estimate mm (pixels)   reference step mm / deg   estimate step mm / deg\n");
  for (size_t i = 0; i + step < n; ++i) {
    const size_t j = i + step;
    const cv::Mat di = depth(i), dj = depth(j);
    const holocap::Transform r = (*ref)[i].world_T_sensor.inverse() * (*ref)[j].world_T_sensor;
    const holocap::Transform e = (*est)[i].world_T_sensor.inverse() * (*est)[j].world_T_sensor;
    const Residual rr = ProjectiveResidual(di, dj, r, depth_scale), re = ProjectiveResidual(di, dj, e, depth_scale);
    sum_ref += rr.mean_mm;
    sum_est += re.mean_mm;
    ++pairs;
    if (std::abs(rr.mean_mm - re.mean_mm) <= margin_mm) continue;
    (rr.mean_mm > re.mean_mm ? ref_worse : est_worse) += 1;
    std::printf("%4zu → %4zu  %6.2f (%6d)          %6.2f (%6d)         %6.1f / %5.2f             %6.1f / %5.2f\n", i, j,
                rr.mean_mm, rr.pixels, re.mean_mm, re.pixels, 1000 * r.translation().norm(),
                Eigen::AngleAxisd(r.rotation()).angle() * 180 / M_PI, 1000 * e.translation().norm(),
                Eigen::AngleAxisd(e.rotation()).angle() * 180 / M_PI);
  }
  std::printf("%d pairs (step %d, depth scale %.3f): mean residual reference %.3f mm, estimate %.3f mm; differing by more than %.1f mm: "
              "%d where the reference is worse, %d where the estimate is worse\n",
              pairs, step, depth_scale, sum_ref / std::max(pairs, 1), sum_est / std::max(pairs, 1), margin_mm, ref_worse,
              est_worse);
  return 0;
}
