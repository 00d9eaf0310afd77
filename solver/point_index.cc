// PointIndex over nanoflann. See solver/point_index.h.
#include "solver/point_index.h"

#include <nanoflann.hpp>

#include <cmath>
#include <limits>

namespace holocap::solver {
namespace {

struct PointsAdaptor {
  const std::vector<Eigen::Vector3f>* points;
  size_t kdtree_get_point_count() const { return points->size(); }
  float kdtree_get_pt(size_t i, size_t d) const { return (*points)[i][static_cast<int>(d)]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};

using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, PointsAdaptor>,
                                                   PointsAdaptor, 3, uint32_t>;

}  // namespace

struct PointIndex::Impl {
  std::vector<Eigen::Vector3f> points;  // finite points only
  std::vector<int> original;            // their index in the caller's span
  PointsAdaptor adaptor{&points};
  std::unique_ptr<KdTree> tree;
};

PointIndex::PointIndex(std::span<const Eigen::Vector3f> points) : impl_(std::make_unique<Impl>()) {
  for (size_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite()) continue;
    impl_->points.push_back(points[i]);
    impl_->original.push_back(static_cast<int>(i));
  }
  impl_->adaptor.points = &impl_->points;
  impl_->tree = std::make_unique<KdTree>(3, impl_->adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  impl_->tree->buildIndex();
}

PointIndex::PointIndex(PointIndex&&) noexcept = default;
PointIndex& PointIndex::operator=(PointIndex&&) noexcept = default;
PointIndex::~PointIndex() = default;

int PointIndex::size() const { return static_cast<int>(impl_->points.size()); }

PointIndex::Neighbour PointIndex::Nearest(const Eigen::Vector3f& query, float radius_m) const {
  Neighbour out;
  if (impl_->points.empty() || !query.allFinite() || !(radius_m > 0)) return out;
  uint32_t index = 0;
  float distance_sq = std::numeric_limits<float>::infinity();
  nanoflann::KNNResultSet<float, uint32_t> result(1);
  result.init(&index, &distance_sq);
  impl_->tree->findNeighbors(result, query.data(), nanoflann::SearchParams());
  if (result.size() == 0 || !(distance_sq <= radius_m * radius_m)) return out;
  out.index = impl_->original[index];
  out.distance_sq = distance_sq;
  return out;
}

}  // namespace holocap::solver
