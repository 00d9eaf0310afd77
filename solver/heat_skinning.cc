// ComputeHeatSkinning: OpenMesh half-edge mesh, cotangent Laplacian, one CHOLMOD solve per node.
// See solver/heat_skinning.h.
#include "solver/heat_skinning.h"

#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Core/System/omstream.hh>  // omerr()
#include <cholmod.h>
#include <fmt/format.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>
#include <numeric>
#include <string_view>
#include <utility>
#include <vector>

namespace holocap::solver {
namespace {

using fusion::kSkinNeighbours;
using OmMesh = OpenMesh::TriMesh_ArrayKernelT<>;

// The surface operators on accepted faces.
struct SurfaceOperators {
  std::vector<double> area;                                // #V lumped vertex areas (D)
  std::vector<std::vector<std::pair<int, double>>> edges;  // #V (neighbour k, L_jk ≥ 0)
  std::vector<double> laplacian_diagonal;                  // #V Σ_k L_jk
  std::vector<bool> isolated;                              // #V no accepted face
  std::vector<int> component;                              // #V connected component id
  int skipped_faces = 0;
  double mean_edge_length = 0;
};

int FindRoot(std::vector<int>& parent, int x) {
  while (parent[x] != x) x = parent[x] = parent[parent[x]];
  return x;
}

double Cotangent(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const double cross = a.cross(b).norm();
  if (!(cross > 0.0)) return 0.0;  // degenerate corner: contributes nothing
  return a.dot(b) / cross;
}

// Coincident vertices (exactly equal positions, e.g. the UV seams of glTF/OBJ meshes) map to the
// first of them, so the diffusion sees one connected surface.
std::vector<int> WeldCoincident(const std::vector<Eigen::Vector3f>& vertices) {
  std::vector<int> order(vertices.size());
  std::iota(order.begin(), order.end(), 0);
  auto less = [&](int a, int b) {
    const Eigen::Vector3f &p = vertices[a], &q = vertices[b];
    if (p.x() != q.x()) return p.x() < q.x();
    if (p.y() != q.y()) return p.y() < q.y();
    if (p.z() != q.z()) return p.z() < q.z();
    return a < b;
  };
  std::sort(order.begin(), order.end(), less);
  std::vector<int> weld(vertices.size());
  for (size_t r = 0; r < order.size(); ++r)
    weld[order[r]] = (r > 0 && vertices[order[r]] == vertices[order[r - 1]]) ? weld[order[r - 1]] : order[r];
  return weld;
}

// Operators on the welded mesh: triangle corners go through `weld`.
Result<SurfaceOperators> BuildOperators(const TriangleMesh& mesh, const std::vector<int>& weld) {
  const int nv = static_cast<int>(mesh.vertices.size());
  OmMesh om;
  std::vector<OmMesh::VertexHandle> handles(nv);
  for (int v = 0; v < nv; ++v) {
    const Eigen::Vector3f& p = mesh.vertices[v];
    handles[v] = om.add_vertex(OmMesh::Point(p.x(), p.y(), p.z()));
  }
  SurfaceOperators ops;
  // OpenMesh reports each refused face on omerr(); we count them instead.
  const bool was_enabled = ::omerr().is_enabled();
  ::omerr().disable();
  try {
    for (const Eigen::Vector3i& original : mesh.triangles) {
      const Eigen::Vector3i t(weld[original[0]], weld[original[1]], weld[original[2]]);
      const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(), b = mesh.vertices[t[1]].cast<double>(),
                            c = mesh.vertices[t[2]].cast<double>();
      if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || !((b - a).cross(c - a).squaredNorm() > 0.0)) {
        ++ops.skipped_faces;
        continue;
      }
      if (!om.add_face(handles[t[0]], handles[t[1]], handles[t[2]]).is_valid()) ++ops.skipped_faces;
    }
  } catch (const std::exception& e) {
    if (was_enabled) ::omerr().enable();
    return InternalError(fmt::format("ComputeHeatSkinning: OpenMesh failed building the half-edge mesh: {}", e.what()));
  }
  if (was_enabled) ::omerr().enable();

  ops.area.assign(nv, 0.0);
  ops.edges.assign(nv, {});
  ops.laplacian_diagonal.assign(nv, 0.0);
  ops.isolated.assign(nv, true);
  std::vector<int> parent(nv);
  std::iota(parent.begin(), parent.end(), 0);
  auto pos = [&](OmMesh::VertexHandle vh) { return mesh.vertices[vh.idx()].cast<double>(); };
  for (OmMesh::FaceHandle fh : om.faces()) {
    int ids[3], c = 0;
    for (OmMesh::VertexHandle vh : om.fv_range(fh)) ids[c++] = vh.idx();
    const Eigen::Vector3d a = mesh.vertices[ids[0]].cast<double>(), b = mesh.vertices[ids[1]].cast<double>(),
                          d = mesh.vertices[ids[2]].cast<double>();
    const double third = (b - a).cross(d - a).norm() / 6.0;
    for (int k = 0; k < 3; ++k) {
      ops.area[ids[k]] += third;
      ops.isolated[ids[k]] = false;
    }
    parent[FindRoot(parent, ids[0])] = FindRoot(parent, ids[1]);
    parent[FindRoot(parent, ids[1])] = FindRoot(parent, ids[2]);
  }
  double length_sum = 0.0;
  int edge_count = 0;
  for (OmMesh::EdgeHandle eh : om.edges()) {
    const OmMesh::HalfedgeHandle h0 = om.halfedge_handle(eh, 0), h1 = om.halfedge_handle(eh, 1);
    const int j = om.from_vertex_handle(h0).idx(), k = om.to_vertex_handle(h0).idx();
    const Eigen::Vector3d pj = mesh.vertices[j].cast<double>(), pk = mesh.vertices[k].cast<double>();
    length_sum += (pk - pj).norm();
    ++edge_count;
    double cot_sum = 0.0;
    for (OmMesh::HalfedgeHandle h : {h0, h1}) {
      if (om.is_boundary(h)) continue;
      const Eigen::Vector3d opposite = pos(om.to_vertex_handle(om.next_halfedge_handle(h)));
      cot_sum += Cotangent(pj - opposite, pk - opposite);
    }
    const double weight = std::max(0.0, 0.5 * cot_sum);  // clamp: M-matrix, non-negative heat
    if (weight == 0.0) continue;
    ops.edges[j].push_back({k, weight});
    ops.edges[k].push_back({j, weight});
    ops.laplacian_diagonal[j] += weight;
    ops.laplacian_diagonal[k] += weight;
  }
  ops.mean_edge_length = edge_count > 0 ? length_sum / edge_count : 0.0;
  ops.component.resize(nv);
  for (int v = 0; v < nv; ++v) ops.component[v] = FindRoot(parent, v);
  return ops;
}

// CHOLMOD's common block, started once per call and finished on scope exit.
class Cholmod {
 public:
  Cholmod() {
    cholmod_start(&common_);
    common_.print = 0;                           // statuses are mapped, not printed
    common_.supernodal = CHOLMOD_SIMPLICIAL;     // small systems
    common_.nmethods = 1;
    common_.method[0].ordering = CHOLMOD_AMD;
    common_.postorder = 0;
  }
  ~Cholmod() { cholmod_finish(&common_); }
  Cholmod(const Cholmod&) = delete;
  Cholmod& operator=(const Cholmod&) = delete;
  cholmod_common* get() { return &common_; }

  // Maps CHOLMOD's status as Ceres' suitesparse.cc does: out of memory is fatal, not positive
  // definite and the rest are failures of this solve.
  Status Check(std::string_view what) const {
    switch (common_.status) {
      case CHOLMOD_OK:
        return OkStatus();
      case CHOLMOD_OUT_OF_MEMORY:
        return ResourceExhaustedError(fmt::format("ComputeHeatSkinning: CHOLMOD out of memory in {}", what));
      case CHOLMOD_NOT_POSDEF:
        return InternalError(fmt::format("ComputeHeatSkinning: CHOLMOD {}: matrix not positive definite", what));
      default:
        return InternalError(fmt::format("ComputeHeatSkinning: CHOLMOD {} failed with status {}", what, common_.status));
    }
  }

 private:
  cholmod_common common_;
};

// Solves (D − tΔ) w = δ_source on `unknowns` (global vertex ids; `local` maps them to 0..n−1 and
// −1 elsewhere), Dirichlet 0 outside. *heat gets n values.
Status SolveNode(const SurfaceOperators& ops, double t, const std::vector<int>& unknowns, const std::vector<int>& local,
                 int source_local, Cholmod* cholmod, std::vector<double>* heat) {
  const int n = static_cast<int>(unknowns.size());
  heat->assign(n, 0.0);
  size_t nnz = n;
  for (int j : unknowns)
    for (const auto& [k, w] : ops.edges[j]) nnz += (local[k] > local[j]) ? 1 : 0;
  cholmod_common* cc = cholmod->get();
  cholmod_triplet* triplet = cholmod_allocate_triplet(n, n, nnz, /*stype=*/1, CHOLMOD_REAL, cc);
  if (triplet == nullptr) return cholmod->Check("allocate_triplet");
  auto* ti = static_cast<int*>(triplet->i);
  auto* tj = static_cast<int*>(triplet->j);
  auto* tx = static_cast<double*>(triplet->x);
  size_t e = 0;
  // Floor the lumped area so a vertex whose accepted faces all have ~zero area still gives a
  // positive pivot (1e-9 of the mean area of the unknowns).
  double mean_area = 0.0;
  for (int j : unknowns) mean_area += ops.area[j];
  mean_area /= std::max(1, n);
  const double area_floor = std::max(1e-9 * mean_area, std::numeric_limits<double>::min());
  for (int r = 0; r < n; ++r) {
    const int j = unknowns[r];
    ti[e] = r;
    tj[e] = r;
    tx[e] = std::max(ops.area[j], area_floor) + t * ops.laplacian_diagonal[j];
    ++e;
    for (const auto& [k, w] : ops.edges[j]) {
      const int c = local[k];
      if (c <= r) continue;  // upper triangle; unknown-free neighbours are Dirichlet 0
      ti[e] = r;
      tj[e] = c;
      tx[e] = -t * w;
      ++e;
    }
  }
  triplet->nnz = e;
  cholmod_sparse* a = cholmod_triplet_to_sparse(triplet, e, cc);
  cholmod_free_triplet(&triplet, cc);
  if (a == nullptr) return cholmod->Check("triplet_to_sparse");
  cholmod_factor* factor = cholmod_analyze(a, cc);
  Status status = cholmod->Check("analyze");
  if (factor == nullptr && status.ok()) status = InternalError("ComputeHeatSkinning: CHOLMOD analyze returned no factor");
  if (factor != nullptr && status.ok()) {
    cholmod_factorize(a, factor, cc);
    status = cholmod->Check("factorize");
    if (status.ok() && factor->minor < static_cast<size_t>(n))
      status = InternalError("ComputeHeatSkinning: CHOLMOD factorize: matrix not positive definite");
  }
  if (status.ok()) {
    cholmod_dense* b = cholmod_zeros(n, 1, CHOLMOD_REAL, cc);
    if (b == nullptr) {
      status = cholmod->Check("zeros");
    } else {
      static_cast<double*>(b->x)[source_local] = 1.0;
      cholmod_dense* x = cholmod_solve(CHOLMOD_A, factor, b, cc);
      if (x == nullptr) {
        status = cholmod->Check("solve");
      } else {
        const double* xv = static_cast<const double*>(x->x);
        for (int r = 0; r < n; ++r) (*heat)[r] = xv[r];
        cholmod_free_dense(&x, cc);
      }
      cholmod_free_dense(&b, cc);
    }
  }
  if (factor != nullptr) cholmod_free_factor(&factor, cc);
  cholmod_free_sparse(&a, cc);
  return status;
}

}  // namespace

Status HeatSkinningOptions::Validate() const {
  if (!(temperature_scale > 0.0f) || !std::isfinite(temperature_scale))
    return InvalidArgumentError(fmt::format(
        "HeatSkinningOptions.temperature_scale = {} must be positive (t = c·h², default 4, try 1–10)",
        temperature_scale));
  if (!(detach_ratio >= 0.0f && detach_ratio < 1.0f))
    return InvalidArgumentError(
        fmt::format("HeatSkinningOptions.detach_ratio = {} must be in [0, 1) (default 1e-4)", detach_ratio));
  return OkStatus();
}

Status ComputeHeatSkinning(const TriangleMesh& key_mesh, const HeatSkinningOptions& options,
                           fusion::DeformationGraph* graph, HeatSkinningReport* report) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (graph == nullptr) return InvalidArgumentError("ComputeHeatSkinning: graph must not be null");
  const int nv = static_cast<int>(key_mesh.vertices.size());
  const int num_nodes = graph->num_nodes();
  if (graph->num_vertices() != nv || graph->vertex_weights.size() != graph->vertex_nodes.size() || num_nodes == 0 ||
      graph->node_vertex.size() != static_cast<size_t>(num_nodes))
    return InvalidArgumentError(fmt::format(
        "ComputeHeatSkinning: the graph ({} nodes, {} skinned vertices) does not belong to this mesh ({} vertices); "
        "build it with BuildDeformationGraph(key_mesh, …) first",
        num_nodes, graph->num_vertices(), nv));
  for (int i = 0; i < num_nodes; ++i)
    if (graph->node_vertex[i] < 0 || graph->node_vertex[i] >= nv)
      return InvalidArgumentError(fmt::format("ComputeHeatSkinning: node {} has vertex {}, outside [0, {})", i,
                                              graph->node_vertex[i], nv));
  for (size_t f = 0; f < key_mesh.triangles.size(); ++f)
    for (int c = 0; c < 3; ++c)
      if (key_mesh.triangles[f][c] < 0 || key_mesh.triangles[f][c] >= nv)
        return InvalidArgumentError(fmt::format("ComputeHeatSkinning: triangle {} refers to vertex {}, outside [0, {})",
                                                f, key_mesh.triangles[f][c], nv));
  for (int v = 0; v < nv; ++v)
    if (!key_mesh.vertices[v].allFinite())
      return InvalidArgumentError(fmt::format("ComputeHeatSkinning: key mesh vertex {} is not finite", v));
  for (int v = 0; v < nv; ++v)
    for (int s = 0; s < kSkinNeighbours; ++s)
      if (graph->vertex_nodes[v][s] >= num_nodes)
        return InvalidArgumentError(fmt::format("ComputeHeatSkinning: vertex {} slot {} names node {} of {}", v, s,
                                                graph->vertex_nodes[v][s], num_nodes));

  const std::vector<int> weld = WeldCoincident(key_mesh.vertices);
  HOLOCAP_ASSIGN_OR_RETURN(const SurfaceOperators ops, BuildOperators(key_mesh, weld));
  HeatSkinningReport rep;
  rep.skipped_faces = ops.skipped_faces;
  rep.mean_edge_length_m = ops.mean_edge_length;
  rep.temperature_m2 = options.temperature_scale * ops.mean_edge_length * ops.mean_edge_length;
  for (int v = 0; v < nv; ++v) {
    if (weld[v] != v) {
      ++rep.welded_vertices;
    } else if (ops.isolated[v]) {
      ++rep.isolated_vertices;
    }
  }

  // S_i as (vertex, slot) lists over welded representatives (a duplicate has its representative's
  // position, hence the same Euclidean slots); isolated vertices keep Euclidean weights.
  std::vector<std::vector<std::pair<int, int>>> members(num_nodes);
  for (int v = 0; v < nv; ++v) {
    if (weld[v] != v || ops.isolated[v]) continue;
    for (int s = 0; s < kSkinNeighbours; ++s)
      if (graph->vertex_nodes[v][s] >= 0) members[graph->vertex_nodes[v][s]].push_back({v, s});
  }

  std::vector<std::array<double, kSkinNeighbours>> heat(nv);
  for (auto& h : heat) h.fill(0.0);
  std::vector<double> peak(num_nodes, 0.0);
  std::vector<int> local(nv, -1), unknowns;
  std::vector<double> solution;
  Cholmod cholmod;
  for (int i = 0; i < num_nodes; ++i) {
    const int source = weld[graph->node_vertex[i]];
    unknowns.clear();
    for (const auto& [v, s] : members[i]) {
      local[v] = static_cast<int>(unknowns.size());
      unknowns.push_back(v);
    }
    if (!unknowns.empty() && local[source] >= 0) {
      HOLOCAP_RETURN_IF_ERROR(
          SolveNode(ops, rep.temperature_m2, unknowns, local, local[source], &cholmod, &solution)
              .WithContext(fmt::format("node {} ({} unknowns)", i, unknowns.size())));
      for (size_t r = 0; r < members[i].size(); ++r) {
        const auto& [v, s] = members[i][r];
        heat[v][s] = std::max(0.0, solution[r]);
        peak[i] = std::max(peak[i], heat[v][s]);
      }
    } else if (!unknowns.empty()) {
      ++rep.sourceless_nodes;
    }
    for (int v : unknowns) local[v] = -1;
  }

  for (int v = 0; v < nv; ++v) {
    if (weld[v] != v || ops.isolated[v]) continue;
    auto& nodes = graph->vertex_nodes[v];
    auto& weights = graph->vertex_weights[v];
    std::array<std::pair<double, int32_t>, kSkinNeighbours> kept;
    int used = 0;
    double total = 0.0;
    for (int s = 0; s < kSkinNeighbours; ++s) {
      const int i = nodes[s];
      if (i < 0) continue;
      const double h = heat[v][s];
      if (h > 0.0 && h >= options.detach_ratio * peak[i]) {
        kept[used++] = {h, i};
        total += h;
      } else {
        ++rep.detached_slots;
      }
    }
    nodes.fill(-1);
    weights.fill(0.0f);
    if (used > 0) {
      for (int a = 1; a < used; ++a)  // insertion sort, heaviest first (≤ 4 entries)
        for (int b = a; b > 0 && kept[b].first > kept[b - 1].first; --b) std::swap(kept[b], kept[b - 1]);
      for (int s = 0; s < used; ++s) {
        nodes[s] = kept[s].second;
        weights[s] = static_cast<float>(kept[s].first / total);
      }
      continue;
    }
    // All detached: the nearest node whose vertex is on the same connected piece of surface.
    ++rep.fallback_vertices;
    const Eigen::Vector3f& p = key_mesh.vertices[v];
    int best_same = -1, best_any = -1;
    float d_same = std::numeric_limits<float>::infinity(), d_any = d_same;
    for (int i = 0; i < num_nodes; ++i) {
      const float d = (graph->node_positions[i] - p).squaredNorm();
      if (d < d_any) {
        d_any = d;
        best_any = i;
      }
      if (ops.component[weld[graph->node_vertex[i]]] == ops.component[v] && d < d_same) {
        d_same = d;
        best_same = i;
      }
    }
    nodes[0] = best_same >= 0 ? best_same : best_any;
    weights[0] = 1.0f;
  }
  for (int v = 0; v < nv; ++v) {
    if (weld[v] == v) continue;
    graph->vertex_nodes[v] = graph->vertex_nodes[weld[v]];
    graph->vertex_weights[v] = graph->vertex_weights[weld[v]];
  }
  if (report != nullptr) *report = rep;
  return OkStatus();
}

}  // namespace holocap::solver
