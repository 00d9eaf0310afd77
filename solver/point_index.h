// PointIndex: nearest-neighbour queries over a fixed set of 3D points (a nanoflann k-d tree kept
// out of the header). Used by the matching passes (solver/non_rigid_matching.h) and the
// correspondence sources (solver/correspondence_source.h) for closest-point association.
//
// Example usage:
//   PointIndex index(cloud.points);                 // copies the points
//   const PointIndex::Neighbour n = index.Nearest(p, 0.05f);
//   if (n.index >= 0) { /* cloud.points[n.index], n.distance_sq */ }
#pragma once

#include <Eigen/Core>
#include <memory>
#include <span>
#include <vector>

namespace holocap::solver {

class PointIndex {
 public:
  struct Neighbour {
    int index = -1;          // into the indexed points; -1 when none lies within the radius
    float distance_sq = 0;   // squared Euclidean distance (metres²)
  };

  // Builds the tree (O(n log n)). Non-finite points are kept but never returned.
  explicit PointIndex(std::span<const Eigen::Vector3f> points);
  PointIndex(PointIndex&&) noexcept;
  PointIndex& operator=(PointIndex&&) noexcept;
  ~PointIndex();

  // The nearest indexed point within `radius_m` of `query` (exact). Thread-safe.
  Neighbour Nearest(const Eigen::Vector3f& query, float radius_m) const;
  int size() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace holocap::solver
