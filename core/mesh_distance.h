// Exact point-to-surface distance queries against a TriangleMesh: an axis-aligned bounding-box
// hierarchy over the triangles (Eigen's unsupported KdBVH) and Ericson's closest point on a
// triangle. Used by `holocap eval` for accuracy and completeness.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(MeshDistance gt, MeshDistance::Build(gt_mesh));
//   const double d_m = gt.Distance(point_m);
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap {

// The point of triangle (a, b, c) closest to p (Ericson, "Real-Time Collision Detection", §5.1.5:
// Voronoi regions of vertices, then edges, then the face). Degenerate triangles are handled: the
// answer is the closest point of the segment or vertex they collapse to.
Eigen::Vector3d ClosestPointOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                       const Eigen::Vector3d& c);

class MeshDistance {
 public:
  struct Closest {
    double distance = 0;                              // Euclidean, mesh units
    Eigen::Vector3d point = Eigen::Vector3d::Zero();  // closest surface point
    int triangle = -1;                                // its triangle index
  };

  // Builds the hierarchy (O(#F log #F)). The mesh is copied; it may be destroyed afterwards.
  // Errors: kInvalidArgument for a mesh without triangles or with an out-of-range vertex index.
  static Result<MeshDistance> Build(const TriangleMesh& mesh);

  MeshDistance(MeshDistance&&) noexcept;
  MeshDistance& operator=(MeshDistance&&) noexcept;
  ~MeshDistance();

  // The closest point of the surface to `p` (exact up to double rounding). Thread-safe.
  Closest Query(const Eigen::Vector3d& p) const;
  double Distance(const Eigen::Vector3d& p) const { return Query(p).distance; }

  size_t num_triangles() const;

 private:
  struct Tree;
  explicit MeshDistance(std::unique_ptr<Tree> tree);
  std::unique_ptr<Tree> tree_;
};

}  // namespace holocap
