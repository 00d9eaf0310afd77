// LearnedPointGrid: a uniform hash grid over a fixed 3D point set for the radius and k-nearest
// queries of the learned correspondence embedding (descriptors within a radius, the kNN affinity
// graph of solver/spectral_embedding.h). Cells are `cell_m` wide; a radius query visits the cells
// the query ball overlaps. Non-finite points are never returned.
//
// Example usage:
//   LearnedPointGrid grid(points, 0.12f);
//   std::vector<int> near;
//   grid.Radius(p, 0.12f, &near);        // indices into points, any order
//   grid.Nearest(p, 10, &near);          // the 10 nearest, closest first
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <unordered_map>
#include <vector>

namespace holocap::solver {

class LearnedPointGrid {
 public:
  LearnedPointGrid(std::span<const Eigen::Vector3f> points, float cell_m);

  // Every point within `radius_m` of `query` (inclusive), appended to *out after clearing it.
  void Radius(const Eigen::Vector3f& query, float radius_m, std::vector<int>* out) const;
  // The `k` nearest points (fewer when the set is smaller), closest first, into *out.
  void Nearest(const Eigen::Vector3f& query, int k, std::vector<int>* out) const;

  int size() const { return static_cast<int>(points_.size()); }

 private:
  int64_t Key(int x, int y, int z) const;
  std::span<const Eigen::Vector3f> points_;
  float cell_m_;
  std::unordered_map<int64_t, std::vector<int>> cells_;
};

}  // namespace holocap::solver
