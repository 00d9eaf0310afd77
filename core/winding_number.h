// The generalized winding number of a triangle mesh (Jacobson, Kavan and Sorkine-Hornung 2013):
// w(p) = Σ_t Ω_t(p) / 4π, Ω_t the signed solid angle of triangle t seen from p (Van Oosterom and
// Strackee 1983). For a closed mesh with outward (counter-clockwise) faces it is 1 inside and 0
// outside, and it degrades gracefully on meshes with holes or self-intersections, which is why
// `holocap eval` uses it to find ground-truth surface buried inside the subject's own solid
// (SurfaceBuried below).
//
// Far clusters are summed with the first-order (dipole) expansion of Barill et al. 2018 ("Fast
// winding numbers for soups and clouds"): a binary tree over the triangles keeps, per node, the
// area-weighted normal sum N and the area-weighted centroid c; a node whose bounding sphere (radius
// r about c) is at distance > beta · r from p contributes N · (c − p) / (4π |c − p|³). Leaves (up to
// 8 triangles) and near nodes are summed exactly. With the default beta = 3 the error stays below
// 2e-2 (1.5e-2 at worst on the test's sphere, 4.4e-2 with beta = 2), far below the 0.5 margin an
// inside test needs.
//
// Written by hand: no Debian package does this (libigl, which has it, is not packaged; CGAL's
// Side_of_triangle_mesh needs a closed, non-self-intersecting mesh, which skinned assets are not).
//
// Example usage:
//   const WindingNumber winding(gt_mesh);
//   const bool inside = winding.At(p) > 0.5;
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/mesh.h"

namespace holocap {

class WindingNumber {
 public:
  // Builds the tree (O(T log T)); the mesh is copied (its vertices and triangles).
  explicit WindingNumber(const TriangleMesh& mesh, double beta = 3.0);

  // w(p) with the far-field expansion. Thread-safe.
  double At(const Eigen::Vector3d& p) const;
  // The exact sum over every triangle (O(T)): the reference At is tested against.
  double Exact(const Eigen::Vector3d& p) const;

 private:
  struct Node {
    Eigen::Vector3d center;       // area-weighted centroid of the node's triangles
    Eigen::Vector3d area_normal;  // Σ ½ (b − a) × (c − a)
    double radius = 0;            // bounding sphere about `center`
    int first = 0, count = 0;     // triangles order_[first, first + count)
    int left = -1, right = -1;    // children (−1: leaf)
  };

  int Build(int first, int count);
  double Solid(int t, const Eigen::Vector3d& p) const;  // Ω_t(p), steradians

  std::vector<Eigen::Vector3d> vertices_;
  std::vector<Eigen::Vector3i> triangles_;
  std::vector<int> order_;  // triangle indices, grouped by node
  std::vector<Node> nodes_;
  double beta_;
};

// Per point (on triangle triangles[i] of `mesh`): true when the point `offset_m` out along that
// triangle's face normal is inside the mesh (winding number > 0.5), i.e. the surface there lies
// inside another part of the same solid (an arm skinned into the torso) or touches it within
// offset_m: no camera can observe it and it bounds no air. Degenerate triangles give false.
// Parallel over points (std::thread). `points` and `triangles` have the same length.
std::vector<bool> SurfaceBuried(const TriangleMesh& mesh, const std::vector<Eigen::Vector3d>& points,
                                const std::vector<int>& triangles, double offset_m = 0.001);

}  // namespace holocap
