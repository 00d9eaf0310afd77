// BlockSparseStructure: the sparsity of the non-rigid normal equations JᵀJ (algorithm.md §6):
// 6×6 blocks, one diagonal block per node and one upper off-diagonal block (a < b) per node pair
// that shares a skinned vertex or a graph edge. Built once per key mesh and graph on the host.
//
// It also holds the per-block *buckets* the device assembly reduces (F4D's
// `associate_pts_to_jtj_*`): OpenCL C 1.2 has no float atomics, so instead of scattering each
// residual's contribution into shared blocks, every block lists the (vertex, slot, slot) and
// (directed edge, role) terms that contribute to it and one work-group sums them in local memory.
// Every contribution is computed exactly once, by the block that owns it.
//
// Shapes:
//   block_row, block_col     #B   node ids, block_row ≤ block_col; diagonal blocks first (block k
//                                 is node k's diagonal, k < #N), then off-diagonal, sorted
//   vertex_offsets           #B+1 CSR into vertex_entries
//   vertex_entries           packed v·16 + s·4 + s′: H(block) += B_sᵀ M_v B_s′ for skin slots s, s′
//                                 of vertex v (node[s] = block_row, node[s′] = block_col)
//   edge_offsets             #B+1 CSR into edge_entries
//   edge_entries             packed e·4 + role, e a directed edge (CSR order of the graph):
//                                 0 tail diagonal, 1 head diagonal, 2 row = tail, 3 row = head
//   row_offsets              #N+1 CSR of block rows for the SpMV (full symmetric matrix)
//   row_entries              per entry (block·2 + transposed, column node)
//   edge_source, edge_target #E   the directed edges (i → j), CSR order of graph.edge_targets
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include "core/status.h"
#include "fusion/deformation_graph.h"

namespace holocap::solver {

struct BlockSparseStructure {
  int num_nodes = 0;
  std::vector<int32_t> block_row, block_col;
  std::vector<int32_t> vertex_offsets, vertex_entries;
  std::vector<int32_t> edge_offsets, edge_entries;
  std::vector<int32_t> row_offsets;
  std::vector<std::pair<int32_t, int32_t>> row_entries;
  std::vector<int32_t> edge_source, edge_target;

  int num_blocks() const { return static_cast<int>(block_row.size()); }
  int num_edges() const { return static_cast<int>(edge_source.size()); }
  // The block id of (a, b) with a ≤ b, or −1 when it is structurally zero. O(log degree).
  int Find(int a, int b) const;
};

// Builds the structure of `graph`. Errors: kInvalidArgument when a skin slot or an edge names a
// node outside [0, #N), or the CSR arrays are inconsistent (naming the array and index).
[[nodiscard]] Result<BlockSparseStructure> BuildBlockSparseStructure(const fusion::DeformationGraph& graph);

}  // namespace holocap::solver
