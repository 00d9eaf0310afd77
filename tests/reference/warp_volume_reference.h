// Plain C++/Eigen references for fusion/kernels/warp_volume.cl, written from algorithm.md (§8,
// §10.2, §10.3, §11) and fusion/warp_volume.h in double precision, independently of the kernels.
// Each function takes the same inputs as its kernel (the previous kernels' device outputs where a
// stage consumes them), so a differential test checks one kernel at a time. Results that hinge on
// float rounding (a projection within 1e-3 px of a pixel border, a distance tie, an sdf within
// 1e-5 m of ±μ, a same-surface score within 1e-4 of C) are flagged ambiguous for the test to skip.
#pragma once

#include <Eigen/Core>
#include <array>
#include <map>
#include <vector>

#include "core/cl/depth_to_vertex.h"
#include "fusion/deformation_graph.h"
#include "fusion/tsdf_volume.h"
#include "fusion/warp_field.h"
#include "reference/tsdf_reference.h"

namespace holocap::reference {

struct RefSkin {
  std::array<int, 4> ids{-1, -1, -1, -1};
  std::array<double, 4> w{0, 0, 0, 0};
  bool ambiguous = false;
};

// The ≤ 4 nearest of `nodes` within `radius` (slots by distance), weights exp(−d²/2σ²) normalised.
RefSkin SkinEuclidean(const std::vector<Eigen::Vector3d>& nodes, const Eigen::Vector3d& x, double radius,
                      double sigma);

// G Σ w_k [R_k (x − g_k) + g_k + t_k] and normalize(G.R Σ w_k R_k n), in double.
Eigen::Vector3d WarpSkinned(const fusion::DeformationGraph& graph, const fusion::WarpField& warp, const RefSkin& skin,
                            const Eigen::Vector3d& x);
Eigen::Vector3d RotateSkinned(const fusion::WarpField& warp, const RefSkin& skin, const Eigen::Vector3d& n);

// §8 projective residual of one warped vertex: min over views, 2 when no view sees it.
double VertexResidual(const std::vector<RefView>& views, const Eigen::Vector3d& v, const Eigen::Vector3d& n, double mu,
                      double normal_min, bool* ambiguous);

// §10.3 pixel skinning of one view. vertex_* are the key mesh's skinning (heat weights or any).
struct RefPixelSkin {
  std::array<int, 4> ids{-1, -1, -1, -1};
  std::array<double, 4> w{0, 0, 0, 0};
  bool ambiguous = false;
};
std::vector<RefPixelSkin> SkinPixels(const RefView& view, const std::vector<Eigen::Vector3d>& warped_vertices,
                                     const std::vector<Eigen::Vector3d>& warped_normals,
                                     const std::vector<std::array<int32_t, 4>>& vertex_nodes,
                                     const std::vector<std::array<float, 4>>& vertex_weights,
                                     const std::vector<Eigen::Vector3d>& warped_nodes, int splat_px, double assoc_m,
                                     double radius, double sigma);

// §10.2 for one view over the key voxels (slot order, 512 per brick), in place. warped: (x̃, flag)
// with flag 0 unskinned, 1 warped, 2 replaced (already reset by the caller); normals (ñ, valid);
// pixel skins of the view as the device produced them. `ambiguous` (one per voxel) is or-ed.
struct FuseRules {
  double truncation_m = 0.025;
  double max_weight = 128;
  double color_max_weight = 128;  // the colour's old value weighs min(W, this)
  double same_surface_min = 0.8;
  double free_space_weight = 0.5;
  double distance_ref_m = 1.2;
};
void FuseKeyView(const std::vector<cl::Float4>& warped, const std::vector<cl::Float4>& normals,
                 const std::vector<cl_int4>& voxel_nodes, const std::vector<cl::Float4>& voxel_weights,
                 const RefView& view, const std::vector<cl_int4>& pixel_nodes,
                 const std::vector<cl::Float4>& pixel_weights, const FuseRules& rules,
                 std::vector<fusion::Voxel>* voxels, std::vector<char>* ambiguous);

// §11: the key cubes rasterised into the data lattice, collisions to the smaller |tsdf|.
struct RefDataVoxel {
  double tsdf = 0, weight = 0;
  double abs_margin = 1e9;  // |d| gap to the runner-up (ambiguous when tiny)
  bool ambiguous = false;
};
std::map<Eigen::Vector3i, RefDataVoxel, Vec3iLess> WarpCubes(const fusion::HostBricks& key,
                                                            const std::vector<cl::Float4>& warped, double voxel_m,
                                                            double edge_min, double edge_max, double weight_scale,
                                                            double max_weight);

}  // namespace holocap::reference
