// Surface-distance metrics between a reconstructed mesh and the ground-truth surface, as
// `holocap eval` reports them (docs/formats.md):
//   accuracy:     distances from points sampled uniformly on the OUTPUT mesh to the GT surface;
//   completeness: the fraction of points sampled uniformly on the GT surface that lie within a
//                 threshold of the output surface.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(SurfaceDistances d, ComputeSurfaceDistances(output, gt, {.num_samples = 20000}));
//   const SurfaceMetrics m = SummarizeSurfaceDistances(d);
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap {

struct SurfaceDistanceOptions {
  int num_samples = 20000;  // points sampled on each mesh
  uint64_t seed = 1;        // sampling seed (the GT side uses seed + 1)
};

// Raw distances in metres, in sample order.
struct SurfaceDistances {
  std::vector<double> accuracy_m;      // output samples → GT surface, #num_samples
  std::vector<double> completeness_m;  // GT samples → output surface, #num_samples
  std::vector<int> accuracy_gt_triangle;  // per accuracy sample: the GT triangle it is closest to
  std::vector<Eigen::Vector3d> completeness_points;  // the GT samples (the GT mesh's frame)
  std::vector<int> completeness_gt_triangle;         // per GT sample: the GT triangle it lies on
};

// Summary statistics of SurfaceDistances, in millimetres and fractions.
struct SurfaceMetrics {
  int64_t accuracy_samples = 0;
  double accuracy_mean_mm = 0;
  double accuracy_rms_mm = 0;
  double accuracy_median_mm = 0;
  double accuracy_p95_mm = 0;
  double accuracy_p999_mm = 0;   // 99.9th percentile: spikes
  double accuracy_max_mm = 0;
  int64_t completeness_samples = 0;
  double completeness_5mm = 0;   // fraction in [0, 1] of GT samples within 5 mm of the output
  double completeness_10mm = 0;  // ... within 10 mm
};

// Both mesh in the same frame, in metres. Parallel over samples (std::thread, at most
// hardware_concurrency threads). Errors: kInvalidArgument for an empty or degenerate mesh, naming
// which one ("output mesh: ..." or "ground-truth mesh: ...").
Result<SurfaceDistances> ComputeSurfaceDistances(const TriangleMesh& output, const TriangleMesh& ground_truth,
                                                 const SurfaceDistanceOptions& options = {});

// Mean, RMS, median, 95th percentile (linear interpolation between order statistics) and max of
// the accuracy distances; completeness fractions at 5 and 10 mm. Pass several frames' distances
// concatenated to get pooled overall numbers. Empty inputs give zero counts and zero values.
SurfaceMetrics SummarizeSurfaceDistances(const SurfaceDistances& distances);

// Per triangle, a discrete curvature in 1/m: the largest angle (radians) between its face normal
// and that of a triangle sharing an edge, divided by the distance between their centroids
// (0 for a triangle without edge neighbours or a degenerate one). `holocap eval` marks the GT
// triangles at or above a quantile of it as the high-curvature region.
std::vector<double> TriangleCurvature(const TriangleMesh& mesh);

// The accuracy distances of the samples whose GT triangle is in `region` (#GT triangles).
SurfaceDistances SelectAccuracy(const SurfaceDistances& distances, const std::vector<bool>& region);

// The q-quantile (q in [0, 1]) of `values` with linear interpolation (numpy's default); 0 if empty.
double Quantile(std::vector<double> values, double q);

}  // namespace holocap
