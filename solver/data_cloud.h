// DataCloud: the data surface of one frame set as oriented points in the world frame, the union of
// every view's vertex and normal maps (one pyramid level, subsampled on a pixel grid). The
// backward matching pass (solver/non_rigid_matching.h) aligns it to the warped key surface, and the
// correspondence sources (solver/correspondence_source.h) search it. It stands in for M2F's data
// mesh (marching cubes of the current-depth-only volume, algorithm.md §7): the same surface
// samples without the TSDF round trip.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <vector>

#include "solver/non_rigid_problem.h"

namespace holocap::solver {

struct DataCloud {
  std::vector<Eigen::Vector3f> points;   // world frame, metres
  std::vector<Eigen::Vector3f> normals;  // world frame, unit
  std::vector<int32_t> views;            // the view each point came from
  int size() const { return static_cast<int>(points.size()); }
};

// Every stride-th pixel in x and y of each view whose vertex and normal are valid (w > 0) and
// finite, moved to the world frame by the view's world_T_depth. stride ≥ 1.
DataCloud ExtractDataCloud(std::span<const HostView> views, int stride);

}  // namespace holocap::solver
