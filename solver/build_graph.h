// BuildDeformationGraph: samples the embedded-deformation (ED) graph of a key mesh and skins the
// mesh to it with Euclidean Gaussian weights (algorithm.md §3). Heat-diffusion skinning, which
// re-weights and detaches these Euclidean slots along the surface, is solver/heat_skinning.h.
//
// Sampling. Vertices are binned into axis-aligned cubes of side `node_spacing_m` (4 cm [F4D],
// anchored at the mesh's bounding-box minimum). A cube holding more than `min_cube_vertices − 1`
// (> 4 [F4D]) vertices gives one node at the cube's **medoid**: the cube vertex minimising the sum
// of Euclidean distances to the cube's other vertices, so the node is a real vertex (M2F, eq. 9's
// one-hot source needs it [paper]), with that vertex's normal. The medoid is exact: candidates are
// visited nearest-to-centroid first and one is skipped only when the triangle-inequality lower
// bound |S(c) − n·d(c, j)| ≤ S(j) from an evaluated candidate c already reaches the best sum
// (the "trimed" pruning of Newling and Fleuret 2017), so large cubes cost far less than O(n²).
// When no cube qualifies (a tiny mesh or a sparse point set) every non-empty cube gives a node, so
// even a one-vertex mesh gets a valid 1-node graph.
//
// Budget. When the nodes would exceed `max_nodes` (4000, `ED_NODES_NUM_MAX` [F4D]), the spacing is
// doubled (4 → 8 cm, F4D's fallback) and the sampling repeated, up to `max_coarsenings` times;
// graph.node_spacing_m reports the spacing actually used and graph.skin_sigma_m the σ derived
// from it.
//
// Node graph: each node's 8 nearest other nodes (`EDNODE_NN` [F4D]), symmetrised (j ∈ NN(i) ⇒ i and
// j are neighbours of each other), capped at 100 neighbours per node by dropping the capped node's
// farthest edges from both ends (a node left without any edge gets its nearest node back), stored
// as CSR with each row sorted by node id. With `max_geodesic_ratio` > 0, an edge is then dropped
// when the shortest path between its nodes' vertices along the mesh's edges is longer than that
// ratio times the chord (an arm node beside the torso; M2F and F4D use the Euclidean graph only;
// written by hand, a bounded Dijkstra per node). A node left without an edge gets its nearest
// node back.
//
// Skinning: each vertex takes its 4 nearest nodes (`NEIGHBOR_EDNODE_NUM` [F4D]) within 3σ, σ =
// spacing / 2.5 (1.6 cm at 4 cm), weighted exp(−d²/(2σ²)) and normalised; slots are ordered by
// distance, unused slots have node −1 and weight 0. A vertex with no node within 3σ takes its
// nearest node with weight 1.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(fusion::DeformationGraph graph, solver::BuildDeformationGraph(key_mesh, {}));
//   HOLOCAP_RETURN_IF_ERROR(solver::ComputeHeatSkinning(key_mesh, {}, &graph));  // optional, §9
//   std::vector<std::array<int32_t, fusion::kSkinNeighbours>> nodes;
//   std::vector<std::array<float, fusion::kSkinNeighbours>> weights;
//   HOLOCAP_RETURN_IF_ERROR(solver::SkinPoints(graph, voxel_centres, /*extra_radius_m=*/0.025f, &nodes, &weights));
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "core/mesh.h"
#include "core/status.h"
#include "fusion/deformation_graph.h"

namespace holocap::solver {

struct BuildGraphOptions {
  float node_spacing_m = 0.04f;  // cube side `ed_nodes_res` [F4D]; must be > 0
  int max_nodes = 4000;          // ED_NODES_NUM_MAX [F4D]; above it the spacing doubles
  int max_coarsenings = 6;       // spacing doublings tried before kResourceExhausted (4 cm → 2.56 m)
  int min_cube_vertices = 5;     // a cube needs this many vertices (> 4 [F4D]) to give a node
  int node_neighbours = fusion::kNodeNeighbours;  // k of the node graph's k-NN (8 [F4D])
  int max_node_degree = 100;     // cap on a node's neighbours after symmetrisation [F4D]
  float sigma_divisor = 2.5f;    // σ = spacing / sigma_divisor [F4D]
  float skin_radius_sigmas = 3.0f;  // skinning radius in σ [F4D]
  // Geodesic pruning (0: off). A node-graph edge is dropped when the shortest path between its
  // nodes' vertices along the mesh's edges is longer than this many times their Euclidean
  // distance (or there is none): an arm node then stops pulling the torso node it only passes
  // near. A mesh without triangles keeps every edge.
  float max_geodesic_ratio = 0.0f;
  // kInvalidArgument naming the field.
  Status Validate() const;
};

// Samples the ED graph of `key_mesh` (positions in key-model space, metres; normals optional:
// when `key_mesh.normals` is empty they are area-weighted triangle normals, and a vertex with no
// non-degenerate triangle gets a zero normal) and fills every DeformationGraph field, with
// vertex_nodes/vertex_weights for all #V vertices. Triangles are only used for normals and the
// geodesic pruning.
// Errors: kInvalidArgument for bad options, an empty mesh (no vertices), a non-finite vertex
// (named by index), normals whose count differs from #V, a triangle index out of range, or an
// extent too large for the cube grid; kResourceExhausted when even the coarsest spacing tried
// gives more than max_nodes nodes.
[[nodiscard]] Result<fusion::DeformationGraph> BuildDeformationGraph(const TriangleMesh& key_mesh,
                                                                     const BuildGraphOptions& options = {});

// Skins arbitrary points (e.g. voxel centres, key-model space) to `graph` with the Euclidean rule
// above, the radius enlarged to 3σ + extra_radius_m (F4D enlarges it by μ for voxels; σ is
// graph.skin_sigma_m and the weights stay exp(−d²/(2σ²)), normalised). Unlike mesh vertices, a
// point with no node within that radius is left unskinned (all slots −1, weights 0): the warps
// then move it by the global rigid transform only (fusion::WarpPoint). *nodes and *weights are
// resized to points.size(). Errors: kInvalidArgument for a graph without nodes, null outputs,
// extra_radius_m < 0 or non-finite, or a non-finite point (named by index).
[[nodiscard]] Status SkinPoints(const fusion::DeformationGraph& graph, std::span<const Eigen::Vector3f> points,
                                float extra_radius_m,
                                std::vector<std::array<int32_t, fusion::kSkinNeighbours>>* nodes,
                                std::vector<std::array<float, fusion::kSkinNeighbours>>* weights);

// The medoid of `points`: the index minimising Σ_j ‖p_i − p_j‖ (exact; ties go to one of the
// minimisers). Exposed for tests. Precondition-free: returns −1 for an empty span.
int FindMedoid(std::span<const Eigen::Vector3f> points);

}  // namespace holocap::solver
