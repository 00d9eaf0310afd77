// Voxel resampling and rotation-invariant local descriptors. See solver/learned_features.h.
#include "solver/learned_features.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "solver/learned_point_grid.h"

namespace holocap::solver {
namespace {

// Linear soft binning of v ∈ [−1, 1] into `bins` bins of h (bin centres at −1 + (i + ½)·2/bins).
void SoftBin(float v, int bins, float* h) {
  const float x = std::clamp((v + 1.0f) * 0.5f * bins - 0.5f, 0.0f, static_cast<float>(bins - 1));
  const int i = std::min(bins - 1, static_cast<int>(x));
  const float f = x - i;
  h[i] += 1.0f - f;
  if (i + 1 < bins) h[i + 1] += f;
}

}  // namespace

Status LearnedFeatureOptions::Validate() const {
  if (!(voxel_m > 0) || !std::isfinite(voxel_m))
    return InvalidArgumentError(fmt::format("LearnedFeatureOptions.voxel_m = {}: must be a positive length", voxel_m));
  if (!(radius_m > voxel_m) || !std::isfinite(radius_m))
    return InvalidArgumentError(fmt::format("LearnedFeatureOptions.radius_m = {}: must exceed voxel_m ({})", radius_m, voxel_m));
  if (shells < 1 || shells > 8)
    return InvalidArgumentError(fmt::format("LearnedFeatureOptions.shells = {}: must be in [1, 8]", shells));
  if (bins < 2 || bins > 16)
    return InvalidArgumentError(fmt::format("LearnedFeatureOptions.bins = {}: must be in [2, 16]", bins));
  return OkStatus();
}

int FeatureDimension(const LearnedFeatureOptions& o) { return o.shells * (3 * o.bins + 1); }

OrientedSamples VoxelSample(std::span<const Eigen::Vector3f> points, std::span<const Eigen::Vector3f> normals,
                            float voxel_m) {
  struct Voxel {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Vector3d normal = Eigen::Vector3d::Zero();
    int count = 0;
    int best = -1;
    float best_d2 = 0;
  };
  auto key = [&](const Eigen::Vector3f& p) {
    const int64_t x = static_cast<int64_t>(std::floor(p.x() / voxel_m)) & 0x1FFFFF;
    const int64_t y = static_cast<int64_t>(std::floor(p.y() / voxel_m)) & 0x1FFFFF;
    const int64_t z = static_cast<int64_t>(std::floor(p.z() / voxel_m)) & 0x1FFFFF;
    return (x << 42) | (y << 21) | z;
  };
  auto usable = [&](size_t i) {
    return points[i].allFinite() && normals[i].allFinite() && normals[i].squaredNorm() > 1e-12f;
  };
  const size_t n = std::min(points.size(), normals.size());
  std::unordered_map<int64_t, int> index;
  std::vector<Voxel> voxels;
  for (size_t i = 0; i < n; ++i) {
    if (!usable(i)) continue;
    auto [it, added] = index.try_emplace(key(points[i]), static_cast<int>(voxels.size()));
    if (added) voxels.emplace_back();
    Voxel& v = voxels[it->second];
    v.sum += points[i].cast<double>();
    v.normal += normals[i].normalized().cast<double>();
    ++v.count;
  }
  for (size_t i = 0; i < n; ++i) {
    if (!usable(i)) continue;
    Voxel& v = voxels[index.at(key(points[i]))];
    const float d2 = (points[i] - (v.sum / v.count).cast<float>()).squaredNorm();
    if (v.best < 0 || d2 < v.best_d2) {
      v.best = static_cast<int>(i);
      v.best_d2 = d2;
    }
  }
  OrientedSamples s;
  for (const Voxel& v : voxels) {
    if (v.normal.squaredNorm() < 1e-12) continue;  // opposite normals cancelled (a sheet's two sides)
    s.points.push_back(points[v.best]);
    s.normals.push_back(v.normal.normalized().cast<float>());
    s.source.push_back(v.best);
  }
  return s;
}

void ComputeLearnedFeatures(const OrientedSamples& samples, const LearnedFeatureOptions& o, Eigen::MatrixXf* out) {
  const int n = static_cast<int>(samples.points.size());
  const int per_shell = 3 * o.bins + 1;
  out->setZero(n, FeatureDimension(o));
  const LearnedPointGrid grid(samples.points, o.radius_m);
  std::vector<int> near;
  std::vector<float> h(static_cast<size_t>(FeatureDimension(o)));
  std::vector<float> count(static_cast<size_t>(o.shells));
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3f& p = samples.points[i];
    const Eigen::Vector3f& np = samples.normals[i];
    grid.Radius(p, o.radius_m, &near);
    std::fill(h.begin(), h.end(), 0.0f);
    std::fill(count.begin(), count.end(), 0.0f);
    int total = 0;
    for (int j : near) {
      // Written out operation for operation as kernels/learned_embedding.cl does it (same shells).
      const Eigen::Vector3f d = samples.points[j] - p;
      const float r = std::sqrt(d.x() * d.x() + d.y() * d.y() + d.z() * d.z());
      if (j == i || !(r > 1e-6f)) continue;
      const int s = std::min(o.shells - 1, static_cast<int>(r / o.radius_m * static_cast<float>(o.shells)));
      const Eigen::Vector3f u = d / r;
      const Eigen::Vector3f& nq = samples.normals[j];
      float* shell = h.data() + s * per_shell;
      SoftBin(u.x() * np.x() + u.y() * np.y() + u.z() * np.z(), o.bins, shell);
      SoftBin(np.x() * nq.x() + np.y() * nq.y() + np.z() * nq.z(), o.bins, shell + o.bins);
      SoftBin(nq.x() * u.x() + nq.y() * u.y() + nq.z() * u.z(), o.bins, shell + 2 * o.bins);
      count[s] += 1.0f;
      ++total;
    }
    for (int s = 0; s < o.shells; ++s) {
      float* shell = h.data() + s * per_shell;
      if (count[s] > 0)
        for (int b = 0; b < 3 * o.bins; ++b) shell[b] /= count[s];
      shell[3 * o.bins] = total > 0 ? count[s] / total : 0.0f;
    }
    out->row(i) = Eigen::Map<const Eigen::RowVectorXf>(h.data(), static_cast<Eigen::Index>(h.size()));
  }
}

}  // namespace holocap::solver
