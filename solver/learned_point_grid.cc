// Uniform hash grid for radius / kNN queries. See solver/learned_point_grid.h.
#include "solver/learned_point_grid.h"

#include <algorithm>
#include <cmath>

namespace holocap::solver {

LearnedPointGrid::LearnedPointGrid(std::span<const Eigen::Vector3f> points, float cell_m)
    : points_(points), cell_m_(cell_m > 0 ? cell_m : 1.0f) {
  for (size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite()) continue;
    const Eigen::Vector3f c = points[i] / cell_m_;
    cells_[Key(static_cast<int>(std::floor(c.x())), static_cast<int>(std::floor(c.y())),
               static_cast<int>(std::floor(c.z())))]
        .push_back(static_cast<int>(i));
  }
}

int64_t LearnedPointGrid::Key(int x, int y, int z) const {
  constexpr int64_t kBits = 21, kMask = (int64_t{1} << kBits) - 1;
  return ((static_cast<int64_t>(x) & kMask) << (2 * kBits)) | ((static_cast<int64_t>(y) & kMask) << kBits) |
         (static_cast<int64_t>(z) & kMask);
}

void LearnedPointGrid::Radius(const Eigen::Vector3f& query, float radius_m, std::vector<int>* out) const {
  out->clear();
  if (!query.allFinite() || !(radius_m >= 0)) return;
  const Eigen::Vector3f lo = (query.array() - radius_m) / cell_m_, hi = (query.array() + radius_m) / cell_m_;
  const float r2 = radius_m * radius_m;
  for (int x = static_cast<int>(std::floor(lo.x())); x <= static_cast<int>(std::floor(hi.x())); ++x)
    for (int y = static_cast<int>(std::floor(lo.y())); y <= static_cast<int>(std::floor(hi.y())); ++y)
      for (int z = static_cast<int>(std::floor(lo.z())); z <= static_cast<int>(std::floor(hi.z())); ++z) {
        const auto it = cells_.find(Key(x, y, z));
        if (it == cells_.end()) continue;
        for (int i : it->second)
          if ((points_[i] - query).squaredNorm() <= r2) out->push_back(i);
      }
}

void LearnedPointGrid::Nearest(const Eigen::Vector3f& query, int k, std::vector<int>* out) const {
  out->clear();
  const int n = size();
  if (k <= 0 || n == 0 || !query.allFinite()) return;
  std::vector<int> found;
  const int want = std::min(k, static_cast<int>(cells_.empty() ? 0 : n));
  bool complete = false;
  for (float r = cell_m_; r <= 32.0f * cell_m_; r *= 2.0f) {
    Radius(query, r, &found);
    // Everything within r is found; the k nearest are final once k of them lie within r.
    if (static_cast<int>(found.size()) >= want) {
      complete = true;
      break;
    }
  }
  if (!complete) {  // far from everything: every finite point, sorted below
    found.clear();
    for (int i = 0; i < n; ++i)
      if (points_[i].allFinite()) found.push_back(i);
  }
  std::sort(found.begin(), found.end(), [&](int a, int b) {
    const float da = (points_[a] - query).squaredNorm(), db = (points_[b] - query).squaredNorm();
    return da != db ? da < db : a < b;
  });
  if (static_cast<int>(found.size()) > k) found.resize(k);
  *out = std::move(found);
}

}  // namespace holocap::solver
