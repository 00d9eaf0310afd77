// Learned-correspondence features (algorithm.md §2.5 [proposal] step 2, issue #11): a per-point
// descriptor of the local 3D geometry within `radius_m`, computed the same way on key-mesh vertices
// and on data points back-projected from the depth views (solver/data_cloud.h), so one model maps
// both to the embedding.
//
// Both sides are first resampled on a `voxel_m` grid (VoxelSample): one representative per
// occupied voxel, the input point nearest the voxel's mean, with the normalised mean normal. This
// makes the point density the same on a mesh and on a depth cloud, whatever the triangulation or
// the camera distance.
//
// Descriptor of a sample p with normal n, over the other samples q within radius_m, in `shells`
// equal radial shells (|q − p|), each histogram soft-binned into `bins` bins over [−1, 1] and
// normalised by the shell's count:
//   elevation   (q − p)·n / |q − p|     (concave below, convex above the tangent plane)
//   normal      n·n_q                   (bending)
//   incidence   n_q·(q − p) / |q − p|   (the point-pair feature angle)
// plus per shell the fraction of all neighbours in it. Only dot products of n, n_q and q − p
// enter, so it is invariant to rotation and translation (articulation moves the whole
// neighbourhood rigidly, to first order). Dimension = shells · (3 · bins + 1).
//
// Example usage:
//   const OrientedSamples s = VoxelSample(cloud.points, cloud.normals, options.voxel_m);
//   Eigen::MatrixXf x;  // #samples × FeatureDimension(options)
//   ComputeLearnedFeatures(s, options, &x);
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <vector>

#include "core/status.h"

namespace holocap::solver {

struct LearnedFeatureOptions {
  float voxel_m = 0.02f;    // resampling grid
  float radius_m = 0.20f;   // neighbourhood (0.12 / 0.18 / 0.20 measured: docs/benchmarks.md)
  int shells = 3;
  int bins = 4;
  Status Validate() const;  // kInvalidArgument naming the field
};

int FeatureDimension(const LearnedFeatureOptions& options);

struct OrientedSamples {
  std::vector<Eigen::Vector3f> points;
  std::vector<Eigen::Vector3f> normals;  // unit
  std::vector<int32_t> source;           // index of the representative in the input
};

// One representative per occupied voxel (see the file comment). Points or normals that are not
// finite, and zero normals, are skipped. Deterministic (voxels in first-visit order).
OrientedSamples VoxelSample(std::span<const Eigen::Vector3f> points, std::span<const Eigen::Vector3f> normals,
                            float voxel_m);

// Descriptors of every sample (rows), neighbours taken among the samples themselves.
void ComputeLearnedFeatures(const OrientedSamples& samples, const LearnedFeatureOptions& options, Eigen::MatrixXf* out);

}  // namespace holocap::solver
