#include "core/trajectory.h"
#include "core/file_io.h"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <sstream>

#include "core/surface_metrics.h"

namespace holocap {
namespace {

namespace fs = std::filesystem;

constexpr const char* kFields[8] = {"timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"};

}  // namespace

Result<std::vector<TimedPose>> ReadTumTrajectory(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return NotFoundError(fmt::format("{}: no such trajectory file (check the path)", path));
  std::ifstream in(path);
  if (!in) return NotFoundError(fmt::format("{}: cannot open trajectory file", path));
  std::vector<TimedPose> poses;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const size_t first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream ss(line);
    std::vector<std::string> words;
    for (std::string w; ss >> w;) words.push_back(w);
    if (words.size() != 8)
      return InvalidArgumentError(fmt::format("{}:{}: expected 8 values 'timestamp tx ty tz qx qy qz qw', found {}",
                                              path, line_no, words.size()));
    double v[8];
    for (int k = 0; k < 8; ++k) {
      const std::string& w = words[k];
      auto [ptr, perr] = std::from_chars(w.data(), w.data() + w.size(), v[k]);
      if (perr != std::errc() || ptr != w.data() + w.size() || !std::isfinite(v[k]))
        return InvalidArgumentError(fmt::format("{}:{}: field '{}': '{}' is not a finite number", path, line_no,
                                                kFields[k], w));
    }
    Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (std::abs(q.norm() - 1.0) > 1e-2)
      return InvalidArgumentError(fmt::format("{}:{}: quaternion (qx qy qz qw) has norm {:.6f}; it must be a unit "
                                              "quaternion", path, line_no, q.norm()));
    q.normalize();
    TimedPose p;
    p.timestamp_s = v[0];
    p.world_T_sensor.linear() = q.toRotationMatrix();
    p.world_T_sensor.translation() = Eigen::Vector3d(v[1], v[2], v[3]);
    poses.push_back(p);
  }
  if (in.bad()) return DataLossError(fmt::format("{}: read error", path));
  return poses;
}

Status WriteTumTrajectory(const std::vector<TimedPose>& poses, const std::string& path) {
  std::string text = "# timestamp tx ty tz qx qy qz qw\n";
  for (const TimedPose& p : poses) {
    const Eigen::Quaterniond q(p.world_T_sensor.rotation());
    const Eigen::Vector3d& t = p.world_T_sensor.translation();
    text += fmt::format("{} {} {} {} {} {} {} {}\n", p.timestamp_s, t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
  }
  return WriteFileAtomically(path, text);
}

std::vector<std::pair<size_t, size_t>> AssociateByTimestamp(const std::vector<TimedPose>& a,
                                                            const std::vector<TimedPose>& b, double max_difference_s) {
  // b's indices sorted by time, for a nearest-neighbour search per a-pose.
  std::vector<size_t> order(b.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t x, size_t y) { return b[x].timestamp_s < b[y].timestamp_s; });
  struct Candidate {
    double dt;
    size_t i, j;
  };
  std::vector<Candidate> candidates;
  for (size_t i = 0; i < a.size(); ++i) {
    const double t = a[i].timestamp_s;
    auto it = std::lower_bound(order.begin(), order.end(), t,
                               [&](size_t j, double value) { return b[j].timestamp_s < value; });
    // Every b within the window is a candidate, so the greedy one-to-one match can fall back.
    for (auto k = it; k != order.end() && b[*k].timestamp_s - t <= max_difference_s; ++k)
      candidates.push_back({std::abs(b[*k].timestamp_s - t), i, *k});
    for (auto k = it; k != order.begin();) {
      --k;
      if (t - b[*k].timestamp_s > max_difference_s) break;
      candidates.push_back({std::abs(b[*k].timestamp_s - t), i, *k});
    }
  }
  std::stable_sort(candidates.begin(), candidates.end(),
                   [](const Candidate& x, const Candidate& y) { return x.dt < y.dt; });
  std::vector<bool> used_a(a.size()), used_b(b.size());
  std::vector<std::pair<size_t, size_t>> pairs;
  for (const Candidate& c : candidates) {
    if (used_a[c.i] || used_b[c.j]) continue;
    used_a[c.i] = used_b[c.j] = true;
    pairs.emplace_back(c.i, c.j);
  }
  std::sort(pairs.begin(), pairs.end(), [&](const auto& x, const auto& y) {
    return a[x.first].timestamp_s < a[y.first].timestamp_s ||
           (a[x.first].timestamp_s == a[y.first].timestamp_s && x.first < y.first);
  });
  return pairs;
}

Result<AteResult> ComputeAte(const std::vector<TimedPose>& ground_truth, const std::vector<TimedPose>& estimate,
                             const TrajectoryMetricsOptions& options) {
  const auto pairs = AssociateByTimestamp(ground_truth, estimate, options.max_time_difference_s);
  if (pairs.size() < 3)
    return InvalidArgumentError(fmt::format(
        "ATE: only {} of {} ground-truth and {} estimated poses have timestamps within {} s; need at least 3 "
        "(do both trajectories use the same clock?)", pairs.size(), ground_truth.size(), estimate.size(),
        options.max_time_difference_s));
  Eigen::Matrix3Xd gt(3, pairs.size()), est(3, pairs.size());
  for (size_t k = 0; k < pairs.size(); ++k) {
    gt.col(k) = ground_truth[pairs[k].first].world_T_sensor.translation();
    est.col(k) = estimate[pairs[k].second].world_T_sensor.translation();
  }
  AteResult r;
  r.num_pairs = static_cast<int64_t>(pairs.size());
  r.ground_truth_T_estimate.matrix() = Eigen::umeyama(est, gt, /*with_scaling=*/false);
  std::vector<double> err(pairs.size());
  double sum = 0, sum2 = 0;
  for (size_t k = 0; k < pairs.size(); ++k) {
    err[k] = (gt.col(k) - r.ground_truth_T_estimate * Eigen::Vector3d(est.col(k))).norm();
    sum += err[k];
    sum2 += err[k] * err[k];
    r.max_m = std::max(r.max_m, err[k]);
  }
  r.mean_m = sum / pairs.size();
  r.rmse_m = std::sqrt(sum2 / pairs.size());
  r.median_m = Quantile(err, 0.5);
  return r;
}

Result<RpeResult> ComputeRpe(const std::vector<TimedPose>& ground_truth, const std::vector<TimedPose>& estimate,
                             const TrajectoryMetricsOptions& options) {
  const auto pairs = AssociateByTimestamp(ground_truth, estimate, options.max_time_difference_s);
  if (pairs.size() < 2)
    return InvalidArgumentError(fmt::format(
        "RPE: only {} of {} ground-truth and {} estimated poses have timestamps within {} s; need at least 2",
        pairs.size(), ground_truth.size(), estimate.size(), options.max_time_difference_s));
  RpeResult r;
  double t_sum = 0, t_sum2 = 0, r_sum = 0, r_sum2 = 0;
  for (size_t k = 0; k + 1 < pairs.size(); ++k) {
    const Transform& g0 = ground_truth[pairs[k].first].world_T_sensor;
    const Transform& g1 = ground_truth[pairs[k + 1].first].world_T_sensor;
    const Transform& p0 = estimate[pairs[k].second].world_T_sensor;
    const Transform& p1 = estimate[pairs[k + 1].second].world_T_sensor;
    const Transform e = (g0.inverse() * g1).inverse() * (p0.inverse() * p1);
    const double t = e.translation().norm();
    const double angle_deg = Eigen::AngleAxisd(e.rotation()).angle() * 180.0 / M_PI;
    t_sum += t;
    t_sum2 += t * t;
    r_sum += angle_deg;
    r_sum2 += angle_deg * angle_deg;
  }
  const double n = static_cast<double>(pairs.size() - 1);
  r.num_pairs = static_cast<int64_t>(pairs.size() - 1);
  r.translation_mean_m = t_sum / n;
  r.translation_rmse_m = std::sqrt(t_sum2 / n);
  r.rotation_mean_deg = r_sum / n;
  r.rotation_rmse_deg = std::sqrt(r_sum2 / n);
  return r;
}

}  // namespace holocap
