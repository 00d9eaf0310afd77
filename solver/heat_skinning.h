// ComputeHeatSkinning: re-weights a DeformationGraph's Euclidean vertex skinning by heat diffusion
// along the key mesh and detaches vertices from nodes the heat does not reach (algorithm.md §9,
// M2F Sec. 3.3), so an arm resting against the torso is no longer dragged by torso nodes.
//
// Per node i, with S_i = {j : i is one of vertex j's skinning nodes} (the Euclidean 4-NN within 3σ
// that BuildDeformationGraph stored), solve (eq. 9 [paper])
//   (D − tΔ) w_i = δ_i   on S_i,   w_i = 0 on every other vertex (Dirichlet),
// with δ_i one-hot at the node's own vertex (graph.node_vertex[i]); D_jj the lumped vertex area
// (⅓ of the incident triangle areas); Δ the cotangent Laplacian (Meyer et al. 2002)
// (Δu)_j = Σ_k L_jk (u_k − u_j), L_jk = max(0, ½(cot α_jk + cot β_jk)) — negative edge weights are
// clamped to 0 [proposal] so D − tΔ is an M-matrix and w_i ≥ 0; t = c·h², h the mean edge length
// (c = temperature_scale, default 4, within the [proposal] range 1–10 of §9).
// Vertex j detaches from node i when w_i(j) < detach_ratio · max_j w_i(j) (1e-4, not exact zero
// [proposal]); the attached weights are renormalised, w̄_ij = w_i(j) / Σ_i' w_i'(j), and the slots
// re-ordered by weight. A vertex whose slots all detach takes weight 1 on the Euclidean-nearest
// node whose own vertex lies in the vertex's connected component of the mesh (so the fallback
// never re-attaches across a gap), or, when its component holds no node, the nearest node.
//
// Solver choice: the paper uses a custom device Gauss–Seidel; here each node's system is factored
// and solved directly with CHOLMOD (simplicial LLᵀ, AMD ordering), one small factorisation per
// node (|S_i| is a few hundred vertices), on the host. That is exact — no sweep budget to miss
// surface-connected vertices (§9, §17.13) — and runs once per key mesh.
//
// Mesh handling: vertices at exactly the same position (the UV seams of glTF/OBJ assets; marching
// cubes output is already welded) are welded first, so a seam is not mistaken for a gap; each
// duplicate gets its representative's weights. The mesh is then loaded into an OpenMesh TriMesh
// (half-edge). OpenMesh refuses faces that would make the surface non-manifold ("complex
// edge/vertex"); those, and degenerate faces (repeated or collinear vertices), are skipped and
// counted. A vertex left without any accepted face is "isolated": it keeps its Euclidean weights.
// The Laplacian and areas use accepted faces only.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(fusion::DeformationGraph graph, solver::BuildDeformationGraph(key_mesh, {}));
//   solver::HeatSkinningReport report;
//   HOLOCAP_RETURN_IF_ERROR(solver::ComputeHeatSkinning(key_mesh, {}, &graph, &report));
#pragma once

#include "core/mesh.h"
#include "core/status.h"
#include "fusion/deformation_graph.h"

namespace holocap::solver {

struct HeatSkinningOptions {
  float temperature_scale = 4.0f;  // c in t = c·h² (h = mean edge length); > 0
  float detach_ratio = 1e-4f;      // detach below this fraction of the node's peak heat; in [0, 1)
  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct HeatSkinningReport {
  int skipped_faces = 0;        // faces OpenMesh refused (non-manifold) or degenerate
  int welded_vertices = 0;      // duplicates of an earlier vertex's exact position (take its weights)
  int isolated_vertices = 0;    // vertices without an accepted face: Euclidean weights kept
  int detached_slots = 0;       // (vertex, node) skinning pairs removed
  int fallback_vertices = 0;    // vertices whose every slot detached (single nearest same-component node)
  int sourceless_nodes = 0;     // nodes whose own vertex is not in S_i or isolated (no heat: all detach)
  double mean_edge_length_m = 0;  // h
  double temperature_m2 = 0;      // t = c·h²
};

// Rewrites graph->vertex_nodes / vertex_weights of a graph built from `key_mesh`
// (BuildDeformationGraph(key_mesh, …)); the nodes and the node graph are unchanged. Weights stay
// non-negative and sum to 1 per vertex. `report` may be null.
// Errors: kInvalidArgument (options, null graph, a graph whose vertex count or node vertices do not
// match the mesh, a triangle index out of range), kInternal (CHOLMOD failed: the message carries
// its status, e.g. "not positive definite"), kResourceExhausted (CHOLMOD out of memory).
[[nodiscard]] Status ComputeHeatSkinning(const TriangleMesh& key_mesh, const HeatSkinningOptions& options,
                                         fusion::DeformationGraph* graph, HeatSkinningReport* report = nullptr);

}  // namespace holocap::solver
