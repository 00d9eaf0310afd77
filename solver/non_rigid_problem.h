// NonRigidProblem: the host (plain C++/Eigen, double) form of the non-rigid energy of
// solver/non_rigid_options.h: data association, residual blocks with analytic Jacobians, energies
// and the block-sparse normal equations. It is the kHostCholmod backend and the reference the
// device kernels (solver/kernels/non_rigid_device.cl) are tested against.
//
// Parameters: per node k a rotation R_k and translation t_k (fusion::WarpField); an LM step is
// 6 numbers per node, x_k = (ω_k, δt_k), applied as R_k ← exp([ω_k]×) R_k, t_k ← t_k + δt_k
// (algorithm.md §4 [proposal], left so(3) increments). The global rigid part is held fixed.
// With a_s = R_k(v − g_k) for skin slot s (node k, weight w_s) and G_R the global rotation:
//   ∂ṽ/∂ω_k = −w_s G_R [a_s]×,  ∂ṽ/∂δt_k = w_s G_R.
// ARAP edge i → j: f_ij = R_i(g_j − g_i) + g_i + t_i − (g_j + t_j), with d = R_i(g_j − g_i):
//   ∂f/∂ω_i = −[d]×, ∂f/∂δt_i = I, ∂f/∂δt_j = −I.
// Data (point-to-plane) residual r = n_dᵀ(p − ṽ) with the *data* normal n_d (world frame). §5.1
// writes the model normal ñ; with n_d and a fixed association (p, n_d) the residual is linear in
// ṽ, so its Jacobian is exact (no derivative of the blended, renormalised ñ is dropped), and the
// minimum lies on the data's tangent planes, as in KinectFusion's point-to-plane ICP. ñ still
// drives the normal gate.
//
// Robust terms use the Triggs-corrected Gauss–Newton block JᵀKJ with K = ρ′·I: φ is
// redescending (ρ″ = −1/τ² < 0), and K = ρ′I + 2ρ″ffᵀ of §5.9 is indefinite once ‖f‖² > τ²/3, so
// — as Ceres' Corrector does for ρ″ ≤ 0 — only the first-order factor is kept. JᵀKJ stays PSD and
// the gradient ρ′Jᵀf is exact.
//
// Conventions: E = Σ weight·ρ(‖f‖²), H = Σ weight·ρ′ JᵀJ, g = Σ weight·ρ′ Jᵀf, the step solves
// (H + μD) x = −g, so the model decrease is −(2gᵀx + xᵀHx).
#pragma once

#include <Eigen/Core>
#include <array>
#include <span>
#include <vector>

#include "core/cl/camera_params.h"
#include "core/cl/depth_to_vertex.h"
#include "core/se3.h"
#include "fusion/deformation_graph.h"
#include "fusion/warp_field.h"
#include "solver/block_sparse_structure.h"
#include "solver/correspondences.h"
#include "solver/non_rigid_options.h"

namespace holocap::solver {

using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Vector6d = Eigen::Matrix<double, 6, 1>;

// One view on the host: the data level's intrinsics, pose and maps (#height by #width, row-major,
// depth-camera frame; w = 0 marks an invalid pixel), as in fusion::ViewLevel.
struct HostView {
  cl::CameraParams camera{};
  Transform world_T_depth = Transform::Identity();
  std::vector<cl::Float4> vertex;
  std::vector<cl::Float4> normal;
  // The foreground silhouette at this level (1 where any level-0 pixel of the block is the subject),
  // from fusion::DeviceView::silhouette; empty when the frame had no mask.
  std::vector<uint8_t> silhouette;
  // Luminance in [0, 1] (0: no colour) and its gradient (dI/du, dI/dv per pixel), as in
  // fusion::ViewLevel; empty unless downloaded for E_color.
  std::vector<float> intensity;
  std::vector<float> gradient;
};

// A data association: key vertex `vertex` seen in view `view` at data point `point` with data
// normal `normal` (world frame).
struct DataPair {
  int32_t vertex = 0;
  int32_t view = 0;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();
  int32_t pixel = -1;  // the view pixel (y·width + x) AssociateData matched; -1 for given pairs
};

enum class Term { kData, kCorr, kReg, kHull, kColor };

// E_hull's soft free-space image of one view (§2.2 in image space; the maths is at "E_hull" in
// solver/kernels/non_rigid_device.cl): texels are (S, depth) per pixel, row-major, S the box-filtered
// fraction of pixels without valid depth, depth the vertex map's z (0 where invalid).
struct HostHullView {
  cl::CameraParams camera{};
  std::array<float, 12> depth_T_world{};  // row-major 3×4, as the device receives it
  std::vector<Eigen::Vector2f> texels;
};

// The hull image of every view from its host silhouette (or, without one, its vertex map's
// validity): 3 rounds of a (2r+1)-pixel box filter in rows then columns, edges replicated, in
// exact integer sums, and the carving depth as the minimum valid depth within ±2 pixels (the
// device's hull_* kernels give the same bits). radius_px in [1, 7].
std::vector<HostHullView> ComputeHullFields(const std::vector<HostView>& views, int radius_px);

// H(X) ∈ [0, 1), the soft union of the views' free space at world point X, in float, operation for
// operation as the device's hull_value (options: min_camera_depth_m, hull_carve_margin_m,
// hull_carve_ramp_m).
float HullValue(const std::vector<HostHullView>& hull, const Eigen::Vector3f& X, const NonRigidOptions& options);
// ∇H by central differences with step options.hull_step_m (the device's nr_hull).
Eigen::Vector3f HullGradient(const std::vector<HostHullView>& hull, const Eigen::Vector3f& X,
                             const NonRigidOptions& options);

// One residual with its Jacobian blocks: f has `rows` (1 or 3) entries; jacobian[s] is ∂f/∂x_node
// (rows × 6 used) for nodes[s], s < num_nodes.
struct ResidualBlock {
  Term term = Term::kData;
  int rows = 1;
  Eigen::Vector3d f = Eigen::Vector3d::Zero();
  int num_nodes = 0;
  std::array<int32_t, fusion::kSkinNeighbours> nodes{};
  std::array<Eigen::Matrix<double, 3, 6>, fusion::kSkinNeighbours> jacobian{};
  double weight = 0;  // λ · (confidence or w_ij)
  double tau = 0;     // robust τ (metres); 0 = plain L2
};

// φ of §5.9 (τ > 0) or s (τ = 0), and its derivative ρ′ = dρ/ds.
double RobustRho(double s, double tau);
double RobustRhoDerivative(double s, double tau);

struct NonRigidProblem {
  const fusion::DeformationGraph* graph = nullptr;
  std::vector<Eigen::Vector3f> vertices;  // #V key-model space
  std::vector<Eigen::Vector3f> normals;   // #V unit
  std::vector<HostView> views;
  Correspondences correspondences;        // vertices in [0, #V)
  std::vector<float> edge_weights;        // w_ij per directed edge (BlockSparseStructure order)
  std::vector<HostHullView> hull;         // E_hull's images (ComputeHullFields); none: no E_hull
  std::vector<float> intensities;         // E_color: #V key luminances in [0, 1] (0: none); empty: no E_color
  NonRigidOptions options;
};

// w_ij of §5.5 per directed edge of `structure`, from the warp at the start of the solve.
std::vector<float> RegularizerEdgeWeights(const fusion::DeformationGraph& graph, const BlockSparseStructure& structure,
                                          const fusion::WarpField& start, float sigma_m);

// The warp of every key vertex/normal in float, operation for operation as the device computes it
// (so both backends make the same association decisions): world-frame positions and unit normals.
void WarpKeySurface(const NonRigidProblem& problem, const fusion::WarpField& warp,
                    std::vector<Eigen::Vector3f>* warped, std::vector<Eigen::Vector3f>* warped_normals);

// Projective association of §5.1 for every (vertex, view): z-buffer of the warped vertices (µm,
// min over a (2r+1)² splat), then the depth, visibility, distance and normal gates.
std::vector<DataPair> AssociateData(const NonRigidProblem& problem, const fusion::WarpField& warp);

// Every residual block (data for `pairs`, correspondences, both directions of every edge, and with
// options.hull_weight > 0 and problem.hull given, E_hull for every vertex without a data pair; with
// options.color_weight > 0, problem.intensities and the views' intensity, E_color for every data
// pair whose pixel and vertex both have a luminance).
std::vector<ResidualBlock> BuildResidualBlocks(const NonRigidProblem& problem, const BlockSparseStructure& structure,
                                               const fusion::WarpField& warp, const std::vector<DataPair>& pairs);

TermEnergies EvaluateEnergies(const std::vector<ResidualBlock>& blocks, int data_residuals);

// H (upper blocks, structure order) and g of the blocks. kInvalidArgument when a residual couples
// two nodes the structure has no block for.
[[nodiscard]] Status AssembleNormalEquations(const BlockSparseStructure& structure,
                                             const std::vector<ResidualBlock>& blocks, std::vector<Matrix6d>* jtj,
                                             Eigen::VectorXd* jtr);

// y = H x for the full symmetric H given by its upper blocks.
Eigen::VectorXd MultiplyBlockSparse(const BlockSparseStructure& structure, const std::vector<Matrix6d>& jtj,
                                    const Eigen::VectorXd& x);

// R_k ← exp([ω_k]×) R_k, t_k ← t_k + δt_k for x = (ω_0, δt_0, ω_1, …).
fusion::WarpField ApplyIncrement(const fusion::WarpField& warp, const Eigen::VectorXd& x);

}  // namespace holocap::solver
