// Separation metrics for ground truth made of several parts (the simulator's `contact` take: two
// subjects approach, touch and separate), as `holocap eval` reports them (docs/formats.md):
//   parts:   the GT mesh's connected components (shared vertices) holding at least
//            `min_part_area_fraction` of its area;
//   gap:     the smallest distance between two parts (from GT samples on one to the other's surface);
//   bridged: the parts are separated (gap > `separated_gap_m`) and one connected component of the
//            OUTPUT mesh has at least `min_bridge_vertices` vertices within `near_m` of each of two
//            of them: surface joins what has come apart.
// A single-part GT (or one whose parts interpenetrate, gap 0) is never "separated".
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(PartSeparation s, MeasurePartSeparation(output, gt, samples.points, samples.triangles));
//   if (s.bridged) ...
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap {

struct PartSeparationOptions {
  double min_part_area_fraction = 0.05;
  double separated_gap_m = 0.010;
  double near_m = 0.005;
  int min_bridge_vertices = 10;
  double contact_radius_m = 0.050;  // a GT triangle whose centroid is within this of another part is in the contact region
};

struct PartSeparation {
  int parts = 0;                 // GT parts (components above the area fraction)
  double gap_m = 0;              // smallest gap between two parts (0 with fewer than two)
  bool separated = false;        // gap_m > separated_gap_m
  bool bridged = false;          // separated, and an output component is near two parts
  int bridge_vertices = 0;       // in the bridging component: the smaller of its two near-vertex counts
  std::vector<int> sample_part;         // per GT sample: its part (−1: below the area fraction, or < 2 parts)
  std::vector<bool> contact_triangles;  // per GT triangle: its centroid within contact_radius_m of another part
};

// `samples` / `sample_triangles`: points on the GT surface and their GT triangles (eval's
// completeness samples). Errors: kInvalidArgument for an empty output or GT mesh.
Result<PartSeparation> MeasurePartSeparation(const TriangleMesh& output, const TriangleMesh& ground_truth,
                                             const std::vector<Eigen::Vector3d>& samples,
                                             const std::vector<int>& sample_triangles,
                                             const PartSeparationOptions& options = {});

// Connected components of a mesh's triangles through shared vertices: per triangle, a component
// id in [0, count); `count` receives the number of components.
std::vector<int> TriangleComponents(const TriangleMesh& mesh, int* count);

}  // namespace holocap
