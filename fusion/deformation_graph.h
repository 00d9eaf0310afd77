// DeformationGraph: the embedded-deformation (ED) graph of a key mesh (algorithm.md §3, §9).
// `fusion` owns the type; `solver` builds it (solver/build_graph.h, solver/heat_skinning.h) and
// the non-rigid solve and the volume warp read it. Plain host data; the solver uploads it.
//
// Shapes (libigl style):
//   node_positions   #N   g_k, key-model space, metres (the medoid vertex's position)
//   node_normals     #N   unit normals (the medoid vertex's normal)
//   node_vertex      #N   key-mesh vertex index of each node's medoid
//   edge_offsets     #N+1 CSR row offsets of the symmetrised 8-NN node graph
//   edge_targets     #E   neighbour node ids; row i = edge_targets[edge_offsets[i] .. edge_offsets[i+1])
//   vertex_nodes     #V   up to kSkinNeighbours node ids per key-mesh vertex, -1 = unused slot
//   vertex_weights   #V   matching weights, non-negative, summing to 1 over used slots
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

#include "core/status.h"

namespace holocap::fusion {

inline constexpr int kSkinNeighbours = 4;  // NEIGHBOR_EDNODE_NUM [F4D]
inline constexpr int kNodeNeighbours = 8;  // EDNODE_NN [F4D]

struct DeformationGraph {
  float node_spacing_m = 0.04f;  // the cube size actually used (4 cm, or the coarser fallback)
  float skin_sigma_m = 0.016f;   // Gaussian skinning σ = spacing / 2.5

  std::vector<Eigen::Vector3f> node_positions;
  std::vector<Eigen::Vector3f> node_normals;
  std::vector<int32_t> node_vertex;

  std::vector<int32_t> edge_offsets;
  std::vector<int32_t> edge_targets;

  std::vector<std::array<int32_t, kSkinNeighbours>> vertex_nodes;
  std::vector<std::array<float, kSkinNeighbours>> vertex_weights;

  int num_nodes() const { return static_cast<int>(node_positions.size()); }
  int num_vertices() const { return static_cast<int>(vertex_nodes.size()); }
};

}  // namespace holocap::fusion
