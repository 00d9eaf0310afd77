// BuildDeformationGraph and SkinPoints. See solver/build_graph.h.
#include "solver/build_graph.h"

#include <fmt/format.h>
#include <nanoflann.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <queue>
#include <utility>

namespace holocap::solver {
namespace {

using fusion::kSkinNeighbours;
using SkinNodes = std::array<int32_t, kSkinNeighbours>;
using SkinWeights = std::array<float, kSkinNeighbours>;

// nanoflann's dataset adaptor over a vector of points.
struct PointsAdaptor {
  const std::vector<Eigen::Vector3f>* points;
  size_t kdtree_get_point_count() const { return points->size(); }
  float kdtree_get_pt(size_t i, size_t d) const { return (*points)[i][static_cast<int>(d)]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};
using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, PointsAdaptor>,
                                                   PointsAdaptor, 3, uint32_t>;

// The largest cube index per axis; keeps the packed 3-axis key inside 63 bits.
constexpr int64_t kMaxCubesPerAxis = int64_t{1} << 20;

struct Cube {
  int64_t key;
  std::vector<int32_t> vertices;
};

// Bins vertices into cubes of `spacing` anchored at `origin`, ordered by cube key (x-major).
Status BinVertices(const std::vector<Eigen::Vector3f>& vertices, const Eigen::Vector3f& origin, float spacing,
                   std::vector<Cube>* cubes) {
  std::vector<std::pair<int64_t, int32_t>> keyed(vertices.size());
  for (size_t v = 0; v < vertices.size(); ++v) {
    const Eigen::Vector3f rel = (vertices[v] - origin) / spacing;
    int64_t idx[3];
    for (int a = 0; a < 3; ++a) {
      const double f = std::floor(static_cast<double>(rel[a]));
      if (f >= static_cast<double>(kMaxCubesPerAxis))
        return InvalidArgumentError(fmt::format(
            "BuildDeformationGraph: the mesh extent is more than {} cubes of node_spacing_m = {} m along one axis; "
            "check the mesh units (metres) or raise node_spacing_m", kMaxCubesPerAxis, spacing));
      idx[a] = std::max<int64_t>(0, static_cast<int64_t>(f));
    }
    keyed[v] = {(idx[0] * kMaxCubesPerAxis + idx[1]) * kMaxCubesPerAxis + idx[2], static_cast<int32_t>(v)};
  }
  std::sort(keyed.begin(), keyed.end());
  cubes->clear();
  for (size_t i = 0; i < keyed.size();) {
    Cube cube{keyed[i].first, {}};
    for (; i < keyed.size() && keyed[i].first == cube.key; ++i) cube.vertices.push_back(keyed[i].second);
    cubes->push_back(std::move(cube));
  }
  return OkStatus();
}

std::vector<Eigen::Vector3f> VertexNormals(const TriangleMesh& mesh) {
  if (!mesh.normals.empty()) return mesh.normals;
  std::vector<Eigen::Vector3f> normals(mesh.vertices.size(), Eigen::Vector3f::Zero());
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3f n = (mesh.vertices[t[1]] - mesh.vertices[t[0]]).cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
    for (int c = 0; c < 3; ++c) normals[t[c]] += n;  // |n| = twice the area: area weighting
  }
  return normals;
}

Status ValidateMesh(const TriangleMesh& mesh) {
  if (mesh.vertices.empty())
    return InvalidArgumentError("BuildDeformationGraph: the key mesh has no vertices; extract or load a mesh first");
  for (size_t v = 0; v < mesh.vertices.size(); ++v)
    if (!mesh.vertices[v].allFinite())
      return InvalidArgumentError(fmt::format(
          "BuildDeformationGraph: key mesh vertex {} is not finite ({}, {}, {}); remove or repair it", v,
          mesh.vertices[v].x(), mesh.vertices[v].y(), mesh.vertices[v].z()));
  if (!mesh.normals.empty() && mesh.normals.size() != mesh.vertices.size())
    return InvalidArgumentError(fmt::format(
        "BuildDeformationGraph: the key mesh has {} normals for {} vertices; give one per vertex or none",
        mesh.normals.size(), mesh.vertices.size()));
  const int nv = static_cast<int>(mesh.vertices.size());
  for (size_t f = 0; f < mesh.triangles.size(); ++f)
    for (int c = 0; c < 3; ++c)
      if (mesh.triangles[f][c] < 0 || mesh.triangles[f][c] >= nv)
        return InvalidArgumentError(fmt::format(
            "BuildDeformationGraph: triangle {} refers to vertex {}, outside [0, {})", f, mesh.triangles[f][c], nv));
  return OkStatus();
}

// The 4 nearest nodes within `radius_m`, Gaussian-weighted and normalised. With `nearest_fallback`
// a query with none in range takes its nearest node with weight 1; otherwise it stays unskinned.
void SkinOne(const KdTree& tree, int num_nodes, const Eigen::Vector3f& p, float sigma_m, float radius_m,
             bool nearest_fallback, SkinNodes* ids, SkinWeights* weights) {
  ids->fill(-1);
  weights->fill(0.0f);
  const size_t k = std::min<size_t>(kSkinNeighbours, static_cast<size_t>(num_nodes));
  uint32_t idx[kSkinNeighbours];
  float d2[kSkinNeighbours];
  const size_t found = tree.knnSearch(p.data(), k, idx, d2);
  const float r2 = radius_m * radius_m;
  const float inv_two_sigma2 = 1.0f / (2.0f * sigma_m * sigma_m);
  int used = 0;
  float total = 0.0f;
  for (size_t s = 0; s < found; ++s) {
    if (d2[s] > r2) break;  // sorted ascending
    (*ids)[used] = static_cast<int32_t>(idx[s]);
    (*weights)[used] = std::exp(-d2[s] * inv_two_sigma2);
    total += (*weights)[used];
    ++used;
  }
  if (used == 0) {
    if (nearest_fallback && found > 0) {
      (*ids)[0] = static_cast<int32_t>(idx[0]);
      (*weights)[0] = 1.0f;
    }
    return;
  }
  for (int s = 0; s < used; ++s) (*weights)[s] /= total;
}

// Drops the edges of `adjacency` (rows sorted, symmetric) whose nodes' vertices are farther apart
// along the mesh's edges than max_geodesic_ratio times their Euclidean distance: one Dijkstra per
// node over the vertex graph, stopped at the largest bound among that node's edges.
void PruneByGeodesic(const TriangleMesh& mesh, const fusion::DeformationGraph& graph, float ratio,
                     std::vector<std::vector<int32_t>>* adjacency) {
  const int nv = static_cast<int>(mesh.vertices.size());
  std::vector<std::vector<std::pair<int32_t, float>>> links(nv);
  for (const Eigen::Vector3i& t : mesh.triangles)
    for (int c = 0; c < 3; ++c) {
      const int a = t[c], b = t[(c + 1) % 3];
      const float len = (mesh.vertices[a] - mesh.vertices[b]).norm();
      links[a].emplace_back(b, len);
      links[b].emplace_back(a, len);
    }
  // An interior edge comes from both of its triangles: keep it once.
  for (auto& row : links) {
    std::sort(row.begin(), row.end());
    row.erase(std::unique(row.begin(), row.end(), [](const auto& x, const auto& y) { return x.first == y.first; }),
              row.end());
  }
  const int n = graph.num_nodes();
  std::vector<float> dist(nv, std::numeric_limits<float>::infinity());
  std::vector<int32_t> touched;
  std::vector<std::vector<int32_t>> kept(n);
  using Item = std::pair<float, int32_t>;
  for (int i = 0; i < n; ++i) {
    float bound = 0.0f;
    for (int32_t j : (*adjacency)[i])
      bound = std::max(bound, ratio * (graph.node_positions[j] - graph.node_positions[i]).norm());
    std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
    const int32_t source = graph.node_vertex[i];
    dist[source] = 0.0f;
    touched.push_back(source);
    queue.emplace(0.0f, source);
    while (!queue.empty()) {
      const auto [d, v] = queue.top();
      queue.pop();
      if (d > dist[v] || d > bound) continue;
      for (const auto& [w, len] : links[v]) {
        const float nd = d + len;
        if (nd < dist[w] && nd <= bound) {
          if (!std::isfinite(dist[w])) touched.push_back(w);
          dist[w] = nd;
          queue.emplace(nd, w);
        }
      }
    }
    for (int32_t j : (*adjacency)[i])
      if (dist[graph.node_vertex[j]] <= ratio * (graph.node_positions[j] - graph.node_positions[i]).norm())
        kept[i].push_back(j);
    for (int32_t v : touched) dist[v] = std::numeric_limits<float>::infinity();
    touched.clear();
  }
  // Symmetric: an edge stays only if both ends kept it (path lengths are symmetric; this guards
  // against float ties at the bound).
  for (int i = 0; i < n; ++i)
    std::erase_if(kept[i], [&](int32_t j) { return !std::binary_search(kept[j].begin(), kept[j].end(), i); });
  *adjacency = std::move(kept);
}

// Symmetrised k-NN node graph as CSR (see the header).
void BuildNodeGraph(const std::vector<Eigen::Vector3f>& nodes, const KdTree& tree, const BuildGraphOptions& o,
                    const TriangleMesh& mesh, fusion::DeformationGraph* graph) {
  const int n = static_cast<int>(nodes.size());
  std::vector<std::vector<int32_t>> adjacency(n);
  const size_t k = std::min<size_t>(static_cast<size_t>(o.node_neighbours) + 1, static_cast<size_t>(n));
  std::vector<uint32_t> idx(k);
  std::vector<float> d2(k);
  std::vector<int32_t> nearest(n, -1);
  for (int i = 0; i < n; ++i) {
    const size_t found = tree.knnSearch(nodes[i].data(), k, idx.data(), d2.data());
    int taken = 0;
    for (size_t s = 0; s < found && taken < o.node_neighbours; ++s) {
      const int j = static_cast<int>(idx[s]);
      if (j == i) continue;
      if (nearest[i] < 0) nearest[i] = j;
      adjacency[i].push_back(j);
      adjacency[j].push_back(i);
      ++taken;
    }
  }
  for (auto& row : adjacency) {
    std::sort(row.begin(), row.end());
    row.erase(std::unique(row.begin(), row.end()), row.end());
  }
  if (o.max_geodesic_ratio > 0 && !mesh.triangles.empty())
    PruneByGeodesic(mesh, *graph, o.max_geodesic_ratio, &adjacency);
  // Cap: a node over max_node_degree drops its farthest edges, from both ends.
  std::vector<std::pair<int32_t, int32_t>> dropped;
  for (int i = 0; i < n; ++i) {
    if (static_cast<int>(adjacency[i].size()) <= o.max_node_degree) continue;
    std::vector<int32_t> by_distance = adjacency[i];
    std::sort(by_distance.begin(), by_distance.end(), [&](int32_t a, int32_t b) {
      return (nodes[a] - nodes[i]).squaredNorm() < (nodes[b] - nodes[i]).squaredNorm();
    });
    for (size_t s = o.max_node_degree; s < by_distance.size(); ++s)
      dropped.emplace_back(std::min(i, by_distance[s]), std::max(i, by_distance[s]));
  }
  if (!dropped.empty()) {
    std::sort(dropped.begin(), dropped.end());
    for (int i = 0; i < n; ++i) {
      std::erase_if(adjacency[i], [&](int32_t j) {
        return std::binary_search(dropped.begin(), dropped.end(), std::make_pair(std::min(i, j), std::max(i, j)));
      });
    }
  }
  // A node the cap or the pruning left without an edge gets its nearest node back.
  for (int i = 0; i < n; ++i) {
    if (!adjacency[i].empty() || nearest[i] < 0) continue;
    const int j = nearest[i];
    adjacency[i].push_back(j);
    adjacency[j].insert(std::upper_bound(adjacency[j].begin(), adjacency[j].end(), i), i);
  }
  graph->edge_offsets.assign(1, 0);
  graph->edge_targets.clear();
  for (int i = 0; i < n; ++i) {
    graph->edge_targets.insert(graph->edge_targets.end(), adjacency[i].begin(), adjacency[i].end());
    graph->edge_offsets.push_back(static_cast<int32_t>(graph->edge_targets.size()));
  }
}

}  // namespace

Status BuildGraphOptions::Validate() const {
  if (!(node_spacing_m > 0.0f) || !std::isfinite(node_spacing_m))
    return InvalidArgumentError(fmt::format(
        "BuildGraphOptions.node_spacing_m = {} must be a positive number of metres (default 0.04)", node_spacing_m));
  if (max_nodes < 1)
    return InvalidArgumentError(fmt::format("BuildGraphOptions.max_nodes = {} must be ≥ 1 (default 4000)", max_nodes));
  if (max_coarsenings < 0 || max_coarsenings > 20)
    return InvalidArgumentError(
        fmt::format("BuildGraphOptions.max_coarsenings = {} must be in [0, 20] (default 6)", max_coarsenings));
  if (min_cube_vertices < 1)
    return InvalidArgumentError(
        fmt::format("BuildGraphOptions.min_cube_vertices = {} must be ≥ 1 (default 5)", min_cube_vertices));
  if (node_neighbours < 1)
    return InvalidArgumentError(
        fmt::format("BuildGraphOptions.node_neighbours = {} must be ≥ 1 (default 8)", node_neighbours));
  if (max_node_degree < node_neighbours)
    return InvalidArgumentError(fmt::format(
        "BuildGraphOptions.max_node_degree = {} must be ≥ node_neighbours = {} (default 100)", max_node_degree,
        node_neighbours));
  if (!(sigma_divisor > 0.0f) || !std::isfinite(sigma_divisor))
    return InvalidArgumentError(
        fmt::format("BuildGraphOptions.sigma_divisor = {} must be positive (default 2.5)", sigma_divisor));
  if (!(skin_radius_sigmas > 0.0f) || !std::isfinite(skin_radius_sigmas))
    return InvalidArgumentError(
        fmt::format("BuildGraphOptions.skin_radius_sigmas = {} must be positive (default 3)", skin_radius_sigmas));
  if (!(max_geodesic_ratio == 0.0f || max_geodesic_ratio >= 1.0f) || !std::isfinite(max_geodesic_ratio))
    return InvalidArgumentError(fmt::format(
        "BuildGraphOptions.max_geodesic_ratio = {} must be 0 (off) or ≥ 1 (a path is never shorter than the chord)",
        max_geodesic_ratio));
  return OkStatus();
}

int FindMedoid(std::span<const Eigen::Vector3f> points) {
  const int n = static_cast<int>(points.size());
  if (n == 0) return -1;
  if (n <= 2) return 0;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3f& p : points) centroid += p.cast<double>();
  centroid /= n;
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::vector<double> to_centroid(n);
  for (int i = 0; i < n; ++i) to_centroid[i] = (points[i].cast<double>() - centroid).squaredNorm();
  std::sort(order.begin(), order.end(), [&](int a, int b) { return to_centroid[a] < to_centroid[b]; });

  // lower[j] ≤ S(j) = Σ_k ‖p_j − p_k‖ by the triangle inequality: S(j) ≥ |S(c) − n·d(c, j)| for
  // every evaluated c. A candidate whose bound reaches the best sum cannot be strictly better.
  std::vector<double> lower(n, 0.0), dist(n);
  double best = std::numeric_limits<double>::infinity();
  int best_index = order[0];
  for (int c : order) {
    if (lower[c] * (1.0 - 1e-12) >= best) continue;  // slack against rounding in the bound
    const Eigen::Vector3d pc = points[c].cast<double>();
    double sum = 0.0;
    for (int k = 0; k < n; ++k) {
      dist[k] = (points[k].cast<double>() - pc).norm();
      sum += dist[k];
    }
    if (sum < best) {
      best = sum;
      best_index = c;
    }
    for (int k = 0; k < n; ++k) lower[k] = std::max(lower[k], std::abs(sum - n * dist[k]));
  }
  return best_index;
}

Result<fusion::DeformationGraph> BuildDeformationGraph(const TriangleMesh& key_mesh, const BuildGraphOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  HOLOCAP_RETURN_IF_ERROR(ValidateMesh(key_mesh));
  const std::vector<Eigen::Vector3f>& vertices = key_mesh.vertices;
  Eigen::Vector3f origin = vertices[0];
  for (const Eigen::Vector3f& v : vertices) origin = origin.cwiseMin(v);

  // Pick the spacing: the finest one whose node count fits the budget.
  std::vector<Cube> cubes;
  float spacing = options.node_spacing_m;
  int threshold = options.min_cube_vertices;
  bool fits = false;
  size_t count = 0;
  for (int attempt = 0; attempt <= options.max_coarsenings; ++attempt) {
    spacing = options.node_spacing_m * static_cast<float>(1 << attempt);
    HOLOCAP_RETURN_IF_ERROR(BinVertices(vertices, origin, spacing, &cubes));
    const size_t qualifying = std::count_if(cubes.begin(), cubes.end(), [&](const Cube& c) {
      return static_cast<int>(c.vertices.size()) >= options.min_cube_vertices;
    });
    // No cube is dense enough (a tiny mesh or sparse points): every non-empty cube gives a node.
    threshold = qualifying > 0 ? options.min_cube_vertices : 1;
    count = qualifying > 0 ? qualifying : cubes.size();
    if (count <= static_cast<size_t>(options.max_nodes)) {
      fits = true;
      break;
    }
  }
  if (!fits)
    return ResourceExhaustedError(fmt::format(
        "BuildDeformationGraph: {} nodes at node_spacing_m = {} m still exceed max_nodes = {} after {} coarsenings; "
        "raise max_nodes or max_coarsenings, or check the mesh units (metres)",
        count, spacing, options.max_nodes, options.max_coarsenings));

  fusion::DeformationGraph graph;
  graph.node_spacing_m = spacing;
  graph.skin_sigma_m = spacing / options.sigma_divisor;
  const std::vector<Eigen::Vector3f> normals = VertexNormals(key_mesh);
  std::vector<Eigen::Vector3f> cube_points;
  for (const Cube& cube : cubes) {
    if (static_cast<int>(cube.vertices.size()) < threshold) continue;
    cube_points.clear();
    for (int32_t v : cube.vertices) cube_points.push_back(vertices[v]);
    const int32_t medoid = cube.vertices[FindMedoid(cube_points)];
    graph.node_vertex.push_back(medoid);
    graph.node_positions.push_back(vertices[medoid]);
    const Eigen::Vector3f& n = normals[medoid];
    const float norm = n.norm();
    graph.node_normals.push_back(norm > 0.0f && std::isfinite(norm) ? Eigen::Vector3f(n / norm)
                                                                     : Eigen::Vector3f::Zero());
  }

  PointsAdaptor adaptor{&graph.node_positions};
  KdTree tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  tree.buildIndex();
  BuildNodeGraph(graph.node_positions, tree, options, key_mesh, &graph);

  const float radius = options.skin_radius_sigmas * graph.skin_sigma_m;
  graph.vertex_nodes.resize(vertices.size());
  graph.vertex_weights.resize(vertices.size());
  for (size_t v = 0; v < vertices.size(); ++v)
    SkinOne(tree, graph.num_nodes(), vertices[v], graph.skin_sigma_m, radius, /*nearest_fallback=*/true,
            &graph.vertex_nodes[v], &graph.vertex_weights[v]);
  return graph;
}

Status SkinPoints(const fusion::DeformationGraph& graph, std::span<const Eigen::Vector3f> points,
                  float extra_radius_m, std::vector<SkinNodes>* nodes, std::vector<SkinWeights>* weights) {
  if (nodes == nullptr || weights == nullptr)
    return InvalidArgumentError("SkinPoints: nodes and weights must not be null");
  if (graph.num_nodes() == 0)
    return InvalidArgumentError("SkinPoints: the graph has no nodes; build it with BuildDeformationGraph");
  if (!(graph.skin_sigma_m > 0.0f) || !std::isfinite(graph.skin_sigma_m))
    return InvalidArgumentError(fmt::format("SkinPoints: graph.skin_sigma_m = {} must be positive", graph.skin_sigma_m));
  if (!(extra_radius_m >= 0.0f) || !std::isfinite(extra_radius_m))
    return InvalidArgumentError(fmt::format(
        "SkinPoints: extra_radius_m = {} must be a non-negative number of metres (e.g. the truncation μ)",
        extra_radius_m));
  for (size_t i = 0; i < points.size(); ++i)
    if (!points[i].allFinite())
      return InvalidArgumentError(fmt::format("SkinPoints: point {} is not finite", i));
  PointsAdaptor adaptor{&graph.node_positions};
  KdTree tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  tree.buildIndex();
  // 3σ as BuildGraphOptions::skin_radius_sigmas' default; the graph stores σ only.
  const float radius = BuildGraphOptions{}.skin_radius_sigmas * graph.skin_sigma_m + extra_radius_m;
  nodes->resize(points.size());
  weights->resize(points.size());
  for (size_t i = 0; i < points.size(); ++i)
    SkinOne(tree, graph.num_nodes(), points[i], graph.skin_sigma_m, radius, /*nearest_fallback=*/false,
            &(*nodes)[i], &(*weights)[i]);
  return OkStatus();
}

}  // namespace holocap::solver
