// Plain C++/Eigen references for fusion/kernels/integrate_volume.cl and marching_cubes.cl, written
// independently of the kernels, in double precision:
//  - ReferenceTsdf: the same integration rules (fusion/integrate_volume.h) on a std::map of bricks.
//    Allocation is computed as "every brick whose box the band segment meets" by a slab test per
//    candidate brick (not a DDA), twice: with boxes shrunk by ε (bricks certainly touched) and grown
//    by ε (possibly touched). Bricks and voxels whose outcome hinges on float rounding (a brick only
//    possibly touched, a projection within 1e-3 px of a pixel border, sdf within 1e-5 m of ±μ) are
//    flagged ambiguous, so a differential test can skip exactly those and assert they are rare.
//  - ReferenceMarchingCubes: a host marching cubes that walks every voxel of every brick, looks up
//    cube corners through a brick map, and welds vertices with a map keyed on (voxel, axis).
//  - Synthetic views (analytic depth and normals of spheres and planes) and their device upload.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <map>
#include <set>
#include <vector>

#include "core/cl/context.h"
#include "core/mesh.h"
#include "core/status.h"
#include "fusion/device_views.h"
#include "fusion/tsdf_volume.h"

namespace holocap::reference {

// One depth view on the host: pinhole, row-major images of width × height.
struct RefView {
  Eigen::Isometry3d world_T_depth = Eigen::Isometry3d::Identity();
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;
  std::vector<float> depth;             // metres along the optical axis, 0 = invalid
  std::vector<Eigen::Vector3f> normal;  // camera frame, unit, facing the camera; 0 = invalid
  std::vector<uint32_t> color;          // 0xAABBGGRR, alpha 255 = valid
  bool has_color = false;
};

// Analytic renders: depth of the nearest hit of each pixel's ray (through the pixel centre,
// integer coordinates), the true surface normal, and `rgb` as colour (alpha 255).
RefView RenderSphere(const Eigen::Isometry3d& world_T_depth, double fx, double fy, double cx, double cy, int width,
                     int height, const Eigen::Vector3d& centre, double radius, uint32_t rgb);
// The plane n·x = offset (world frame, n unit) in front of the camera, up to 4 m deep.
RefView RenderPlane(const Eigen::Isometry3d& world_T_depth, double fx, double fy, double cx, double cy, int width,
                    int height, const Eigen::Vector3d& n, double offset, uint32_t rgb);

// Level 0 of a DeviceView (depth_m, normal, colour, camera) from a RefView; levels 1–2 are left
// empty (integration reads only level 0).
Result<fusion::DeviceView> UploadView(const cl::Context& ctx, const RefView& view);

struct RefVoxel {
  double tsdf = 1.0;
  double weight = 0.0;
  std::array<int, 3> rgb{0, 0, 0};
  bool has_color = false;
  bool ambiguous = false;
};

struct RefBrick {
  std::array<RefVoxel, fusion::kBrickVoxels> voxels;  // x fastest, then y, then z
  bool ambiguous = false;  // ever only "possibly" touched
};

struct Vec3iLess {
  bool operator()(const Eigen::Vector3i& a, const Eigen::Vector3i& b) const {
    return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
  }
};

struct RefIntegrateRules {
  double voxel_m = 0.005;
  double truncation_m = 0.025;
  double max_weight = 128;
  double color_max_weight = 128;  // the colour's old value weighs min(W, this)
  double free_space_weight = 0.5;
  double incidence_ref = 0.75;
  double distance_ref_m = 1.2;
  int allocation_stride = 1;  // bands of every allocation_stride-th pixel in x and y touch bricks
};

class ReferenceTsdf {
 public:
  explicit ReferenceTsdf(const RefIntegrateRules& rules) : rules_(rules) {}
  // Integrates one frame of views, in order. Returns the bricks certainly touched this frame.
  std::set<Eigen::Vector3i, Vec3iLess> Integrate(const std::vector<RefView>& views);
  const std::map<Eigen::Vector3i, RefBrick, Vec3iLess>& bricks() const { return bricks_; }

  // The bricks certainly / possibly touched by the bands of `view`.
  void TouchedBricks(const RefView& view, std::set<Eigen::Vector3i, Vec3iLess>* certain,
                     std::set<Eigen::Vector3i, Vec3iLess>* possible) const;

 private:
  RefIntegrateRules rules_;
  std::map<Eigen::Vector3i, RefBrick, Vec3iLess> bricks_;
};

// Host marching cubes over `bricks` (same tables, independent traversal): cubes whose 8 corners
// have weight > min_weight, vertices welded on (voxel, axis), counter-clockwise from outside.
// Positions only (no normals or colours).
TriangleMesh ReferenceMarchingCubes(const fusion::HostBricks& bricks, double voxel_m, double min_weight = 0.0);

}  // namespace holocap::reference
