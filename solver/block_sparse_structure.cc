// BlockSparseStructure: see solver/block_sparse_structure.h.
#include "solver/block_sparse_structure.h"

#include <fmt/format.h>

#include <algorithm>

namespace holocap::solver {

int BlockSparseStructure::Find(int a, int b) const {
  if (a > b) std::swap(a, b);
  if (a < 0 || b >= num_nodes) return -1;
  if (a == b) return a;
  const std::pair<int32_t, int32_t> key{a, b};
  // Off-diagonal blocks are sorted by (row, col).
  int lo = num_nodes, hi = num_blocks();
  while (lo < hi) {
    const int mid = (lo + hi) / 2;
    const std::pair<int32_t, int32_t> m{block_row[mid], block_col[mid]};
    if (m < key) lo = mid + 1;
    else hi = mid;
  }
  if (lo < num_blocks() && block_row[lo] == a && block_col[lo] == b) return lo;
  return -1;
}

Result<BlockSparseStructure> BuildBlockSparseStructure(const fusion::DeformationGraph& graph) {
  const int n = graph.num_nodes();
  const int nv = graph.num_vertices();
  if (static_cast<int>(graph.edge_offsets.size()) != n + 1 || graph.edge_offsets.front() != 0 ||
      graph.edge_offsets.back() != static_cast<int>(graph.edge_targets.size()))
    return InvalidArgumentError(fmt::format(
        "DeformationGraph.edge_offsets must have #N+1 = {} entries from 0 to #edge_targets = {}", n + 1,
        graph.edge_targets.size()));
  if (graph.vertex_weights.size() != graph.vertex_nodes.size())
    return InvalidArgumentError("DeformationGraph.vertex_weights and vertex_nodes must have #V entries each");
  BlockSparseStructure s;
  s.num_nodes = n;
  std::vector<std::pair<int32_t, int32_t>> pairs;
  for (int v = 0; v < nv; ++v)
    for (int a = 0; a < fusion::kSkinNeighbours; ++a) {
      const int na = graph.vertex_nodes[v][a];
      if (na < -1 || na >= n)
        return InvalidArgumentError(fmt::format("DeformationGraph.vertex_nodes[{}][{}] = {} is outside [-1, {})", v, a, na, n));
      for (int b = 0; b < fusion::kSkinNeighbours; ++b) {
        const int nb = graph.vertex_nodes[v][b];
        if (na >= 0 && nb >= 0 && na < nb) pairs.emplace_back(na, nb);
      }
    }
  for (int i = 0; i < n; ++i) {
    if (graph.edge_offsets[i + 1] < graph.edge_offsets[i])
      return InvalidArgumentError(fmt::format("DeformationGraph.edge_offsets decreases at node {}", i));
    for (int e = graph.edge_offsets[i]; e < graph.edge_offsets[i + 1]; ++e) {
      const int j = graph.edge_targets[e];
      if (j < 0 || j >= n || j == i)
        return InvalidArgumentError(fmt::format("DeformationGraph.edge_targets[{}] = {} (node {}) is not another node in [0, {})",
                                                e, j, i, n));
      s.edge_source.push_back(i);
      s.edge_target.push_back(j);
      pairs.emplace_back(std::min(i, j), std::max(i, j));
    }
  }
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  for (int k = 0; k < n; ++k) {
    s.block_row.push_back(k);
    s.block_col.push_back(k);
  }
  for (const auto& [a, b] : pairs) {
    s.block_row.push_back(a);
    s.block_col.push_back(b);
  }
  const int nb = s.num_blocks();

  // Buckets: count, then fill (CSR).
  std::vector<std::vector<int32_t>> vbuckets(nb), ebuckets(nb);
  for (int v = 0; v < nv; ++v)
    for (int a = 0; a < fusion::kSkinNeighbours; ++a)
      for (int b = 0; b < fusion::kSkinNeighbours; ++b) {
        const int na = graph.vertex_nodes[v][a], nbn = graph.vertex_nodes[v][b];
        if (na < 0 || nbn < 0 || na > nbn) continue;
        const int blk = s.Find(na, nbn);
        vbuckets[blk].push_back(v * 16 + a * 4 + b);
      }
  for (int e = 0; e < s.num_edges(); ++e) {
    const int i = s.edge_source[e], j = s.edge_target[e];
    ebuckets[i].push_back(e * 4 + 0);
    ebuckets[j].push_back(e * 4 + 1);
    if (i < j) ebuckets[s.Find(i, j)].push_back(e * 4 + 2);
    else ebuckets[s.Find(j, i)].push_back(e * 4 + 3);
  }
  s.vertex_offsets.assign(nb + 1, 0);
  s.edge_offsets.assign(nb + 1, 0);
  for (int b = 0; b < nb; ++b) {
    s.vertex_offsets[b + 1] = s.vertex_offsets[b] + static_cast<int>(vbuckets[b].size());
    s.edge_offsets[b + 1] = s.edge_offsets[b] + static_cast<int>(ebuckets[b].size());
    s.vertex_entries.insert(s.vertex_entries.end(), vbuckets[b].begin(), vbuckets[b].end());
    s.edge_entries.insert(s.edge_entries.end(), ebuckets[b].begin(), ebuckets[b].end());
  }

  // SpMV rows of the full symmetric matrix.
  std::vector<std::vector<std::pair<int32_t, int32_t>>> rows(n);
  for (int b = 0; b < nb; ++b) {
    rows[s.block_row[b]].emplace_back(b * 2 + 0, s.block_col[b]);
    if (s.block_row[b] != s.block_col[b]) rows[s.block_col[b]].emplace_back(b * 2 + 1, s.block_row[b]);
  }
  s.row_offsets.assign(n + 1, 0);
  for (int i = 0; i < n; ++i) {
    s.row_offsets[i + 1] = s.row_offsets[i] + static_cast<int>(rows[i].size());
    s.row_entries.insert(s.row_entries.end(), rows[i].begin(), rows[i].end());
  }
  return s;
}

}  // namespace holocap::solver
