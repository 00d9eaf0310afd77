// WarpField: the per-node rigid transforms of a DeformationGraph plus a global rigid transform
// (algorithm.md §4, 6 DoF per node). A key-space point v skinned to nodes k with weights w_k warps to
//   ṽ = global · Σ_k w_k [R_k (v − g_k) + g_k + t_k],   ñ = normalize(global.R · Σ_k w_k R_k n).
// `fusion` owns the type (the volume warp reads it); `solver` writes it.
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

#include "core/se3.h"
#include "fusion/deformation_graph.h"

namespace holocap::fusion {

struct WarpField {
  Transform global = Transform::Identity();     // data_T_key rigid part (R, T), applied last
  std::vector<Eigen::Matrix3f> node_rotations;  // R_k, #N
  std::vector<Eigen::Vector3f> node_translations;  // t_k, #N

  static WarpField Identity(int num_nodes) {
    WarpField w;
    w.node_rotations.assign(num_nodes, Eigen::Matrix3f::Identity());
    w.node_translations.assign(num_nodes, Eigen::Vector3f::Zero());
    return w;
  }
  int num_nodes() const { return static_cast<int>(node_rotations.size()); }
};

// The host warp of one point / normal with explicit skinning (the reference the device kernels are
// tested against). Unused slots have node id -1.
inline Eigen::Vector3f WarpPoint(const DeformationGraph& graph, const WarpField& warp,
                                 const std::array<int32_t, kSkinNeighbours>& nodes,
                                 const std::array<float, kSkinNeighbours>& weights,
                                 const Eigen::Vector3f& v) {
  Eigen::Vector3f blended = Eigen::Vector3f::Zero();
  float total = 0.0f;
  for (int s = 0; s < kSkinNeighbours; ++s) {
    const int k = nodes[s];
    if (k < 0) continue;
    const Eigen::Vector3f& g = graph.node_positions[k];
    blended += weights[s] * (warp.node_rotations[k] * (v - g) + g + warp.node_translations[k]);
    total += weights[s];
  }
  if (total <= 0.0f) blended = v;  // unskinned: rigid part only
  return (warp.global.cast<float>() * blended);
}

inline Eigen::Vector3f WarpNormal(const WarpField& warp,
                                  const std::array<int32_t, kSkinNeighbours>& nodes,
                                  const std::array<float, kSkinNeighbours>& weights,
                                  const Eigen::Vector3f& n) {
  Eigen::Vector3f blended = Eigen::Vector3f::Zero();
  for (int s = 0; s < kSkinNeighbours; ++s) {
    if (nodes[s] < 0) continue;
    blended += weights[s] * (warp.node_rotations[nodes[s]] * n);
  }
  if (blended.squaredNorm() == 0.0f) blended = n;
  return (warp.global.linear().cast<float>() * blended).normalized();
}

}  // namespace holocap::fusion
