// BuildDeformationGraph / SkinPoints / FindMedoid (solver/build_graph.h): the medoid against a
// brute-force O(n²) search, node placement against an independent re-binning, node counts against
// the expected number of cubes a surface of known area cuts, the budget fallback, the node graph
// against brute-force k-NN, skinning against brute-force nearest nodes, tiny meshes, real data
// (CesiumMan) and the errors.
#include "solver/build_graph.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <map>
#include <numbers>
#include <random>
#include <set>
#include <tuple>

#include "capture/simulator/subject.h"
#include "solver/graph_test_meshes.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

using fusion::DeformationGraph;
using fusion::kSkinNeighbours;

double DistanceSum(std::span<const Eigen::Vector3f> points, int i) {
  double s = 0;
  for (const Eigen::Vector3f& p : points) s += (p.cast<double>() - points[i].cast<double>()).norm();
  return s;
}

double BruteForceMedoidSum(std::span<const Eigen::Vector3f> points) {
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i < static_cast<int>(points.size()); ++i) best = std::min(best, DistanceSum(points, i));
  return best;
}

TEST(FindMedoidTest, MatchesBruteForceOnRandomClouds) {
  std::mt19937 prng(11);
  std::uniform_real_distribution<float> u(0.0f, 0.04f);
  std::normal_distribution<float> g(0.0f, 0.01f);
  for (int n : {1, 2, 3, 5, 17, 64, 200, 450}) {
    for (int trial = 0; trial < 3; ++trial) {
      std::vector<Eigen::Vector3f> pts(n);
      // Mix uniform and clustered-plus-outlier clouds so the medoid is not at the centroid.
      for (int i = 0; i < n; ++i)
        pts[i] = trial == 0 ? Eigen::Vector3f(u(prng), u(prng), u(prng))
                            : Eigen::Vector3f(g(prng), g(prng), 0.002f * g(prng)) +
                                  (i % 7 == 0 ? Eigen::Vector3f(0.03f, 0.0f, 0.0f) : Eigen::Vector3f::Zero());
      const int m = FindMedoid(pts);
      ASSERT_GE(m, 0);
      ASSERT_LT(m, n);
      EXPECT_NEAR(DistanceSum(pts, m), BruteForceMedoidSum(pts), 1e-9 * (1 + BruteForceMedoidSum(pts)))
          << "n = " << n << ", trial " << trial;
    }
  }
  EXPECT_EQ(FindMedoid({}), -1);
}

TEST(FindMedoidTest, IsNotTheVertexNearestTheCentroid) {
  // On a line {0, 0.1, 0.2, 0.3, 9}: the centroid 1.92 is nearest 0.3, the medoid is the median 0.2.
  const std::vector<Eigen::Vector3f> pts = {{0, 0, 0}, {0.1f, 0, 0}, {0.2f, 0, 0}, {0.3f, 0, 0}, {9, 0, 0}};
  EXPECT_EQ(FindMedoid(pts), 2);
}

// Brute-force cube membership with the documented binning (bbox minimum, floor).
std::map<std::tuple<int, int, int>, std::vector<int>> Cubes(const TriangleMesh& mesh, float spacing) {
  Eigen::Vector3f lo = mesh.vertices[0];
  for (const auto& v : mesh.vertices) lo = lo.cwiseMin(v);
  std::map<std::tuple<int, int, int>, std::vector<int>> cubes;
  for (int v = 0; v < static_cast<int>(mesh.vertices.size()); ++v) {
    const Eigen::Vector3f c = (mesh.vertices[v] - lo) / spacing;
    cubes[{static_cast<int>(std::floor(c.x())), static_cast<int>(std::floor(c.y())),
           static_cast<int>(std::floor(c.z()))}].push_back(v);
  }
  return cubes;
}

void ExpectValidGraph(const DeformationGraph& g, const TriangleMesh& mesh) {
  const int n = g.num_nodes();
  ASSERT_GT(n, 0);
  ASSERT_EQ(g.node_normals.size(), static_cast<size_t>(n));
  ASSERT_EQ(g.node_vertex.size(), static_cast<size_t>(n));
  ASSERT_EQ(g.edge_offsets.size(), static_cast<size_t>(n + 1));
  ASSERT_EQ(g.edge_offsets.back(), static_cast<int>(g.edge_targets.size()));
  EXPECT_NEAR(g.skin_sigma_m, g.node_spacing_m / 2.5f, 1e-7f);
  std::set<std::pair<int, int>> edges;
  for (int i = 0; i < n; ++i) {
    ASSERT_GE(g.node_vertex[i], 0);
    ASSERT_LT(g.node_vertex[i], static_cast<int>(mesh.vertices.size()));
    EXPECT_EQ(g.node_positions[i], mesh.vertices[g.node_vertex[i]]) << "node " << i << " is not its vertex";
    const int begin = g.edge_offsets[i], end = g.edge_offsets[i + 1];
    if (n > 1) {
      EXPECT_GE(end - begin, 1) << "node " << i << " has no neighbour";
    }
    EXPECT_LE(end - begin, 100);
    for (int e = begin; e < end; ++e) {
      const int j = g.edge_targets[e];
      ASSERT_GE(j, 0);
      ASSERT_LT(j, n);
      EXPECT_NE(j, i) << "self loop at node " << i;
      if (e > begin) {
        EXPECT_LT(g.edge_targets[e - 1], j) << "row " << i << " not sorted/unique";
      }
      edges.insert({i, j});
    }
  }
  for (const auto& [i, j] : edges) EXPECT_TRUE(edges.count({j, i})) << "edge " << i << "→" << j << " not symmetric";
  ASSERT_EQ(g.vertex_nodes.size(), mesh.vertices.size());
  ASSERT_EQ(g.vertex_weights.size(), mesh.vertices.size());
  for (size_t v = 0; v < mesh.vertices.size(); ++v) {
    float sum = 0;
    int used = 0;
    for (int s = 0; s < kSkinNeighbours; ++s) {
      if (g.vertex_nodes[v][s] < 0) {
        EXPECT_EQ(g.vertex_weights[v][s], 0.0f);
        continue;
      }
      EXPECT_EQ(used, s) << "vertex " << v << ": used slots must come first";
      ++used;
      EXPECT_LT(g.vertex_nodes[v][s], n);
      EXPECT_GE(g.vertex_weights[v][s], 0.0f);
      sum += g.vertex_weights[v][s];
    }
    EXPECT_GE(used, 1) << "vertex " << v << " is unskinned";
    EXPECT_NEAR(sum, 1.0f, 1e-5f) << "vertex " << v;
  }
}

TEST(BuildDeformationGraphTest, NodesAreCubeMedoidsOfDenseCubes) {
  const TriangleMesh sphere = testing::MakeUvSphere(0.15f, 40, 80);
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(sphere, {}));
  ExpectValidGraph(g, sphere);
  EXPECT_FLOAT_EQ(g.node_spacing_m, 0.04f);
  const auto cubes = Cubes(sphere, 0.04f);
  int dense = 0;
  std::set<int> node_vertices(g.node_vertex.begin(), g.node_vertex.end());
  for (const auto& [key, members] : cubes) {
    if (members.size() <= 4) {
      for (int v : members) EXPECT_FALSE(node_vertices.count(v)) << "a sparse cube gave a node";
      continue;
    }
    ++dense;
    std::vector<Eigen::Vector3f> pts;
    int node_here = -1;
    for (int v : members) {
      pts.push_back(sphere.vertices[v]);
      if (node_vertices.count(v)) {
        EXPECT_EQ(node_here, -1) << "two nodes in one cube";
        node_here = static_cast<int>(pts.size()) - 1;
      }
    }
    ASSERT_GE(node_here, 0) << "a dense cube gave no node";
    EXPECT_NEAR(DistanceSum(pts, node_here), BruteForceMedoidSum(pts), 1e-9 * BruteForceMedoidSum(pts));
  }
  EXPECT_EQ(g.num_nodes(), dense);
}

TEST(BuildDeformationGraphTest, NodeCountMatchesSurfaceArea) {
  // A random surface of area A cuts about 1.5·A/s² cubes of side s (Cauchy: the mean of
  // |n_x| + |n_y| + |n_z| is 3/2); cubes with ≤ 4 vertices (clipped corners) are dropped, so the
  // count lands a little below.
  const float s = 0.04f;
  {
    const float r = 0.3f;
    const TriangleMesh sphere = testing::MakeUvSphere(r, 100, 200);
    ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(sphere, {}));
    const double expected = 1.5 * 4 * std::numbers::pi * r * r / (s * s);
    EXPECT_GT(g.num_nodes(), 0.7 * expected);
    EXPECT_LT(g.num_nodes(), 1.1 * expected);
  }
  {
    const float r = 0.12f, h = 0.8f;
    const TriangleMesh tube = testing::MakeTube(r, 0.0f, h, 161, 150);
    ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(tube, {}));
    // A vertical tube: n_y = 0, mean |cos θ| + |sin θ| = 4/π.
    const double expected = 4 / std::numbers::pi * 2 * std::numbers::pi * r * h / (s * s);
    EXPECT_GT(g.num_nodes(), 0.7 * expected);
    EXPECT_LT(g.num_nodes(), 1.1 * expected);
  }
}

TEST(BuildDeformationGraphTest, CoarsensWhenOverBudget) {
  const TriangleMesh sphere = testing::MakeUvSphere(0.3f, 100, 200);
  ASSERT_OK_AND_ASSIGN(DeformationGraph fine, BuildDeformationGraph(sphere, {}));
  BuildGraphOptions o;
  o.max_nodes = fine.num_nodes() - 1;
  ASSERT_OK_AND_ASSIGN(DeformationGraph coarse, BuildDeformationGraph(sphere, o));
  EXPECT_FLOAT_EQ(coarse.node_spacing_m, 0.08f);
  EXPECT_NEAR(coarse.skin_sigma_m, 0.032f, 1e-7f);
  EXPECT_LE(coarse.num_nodes(), o.max_nodes);
  // Twice the spacing: about a quarter of the nodes.
  EXPECT_GT(coarse.num_nodes(), 0.15 * fine.num_nodes());
  EXPECT_LT(coarse.num_nodes(), 0.4 * fine.num_nodes());
  ExpectValidGraph(coarse, sphere);
  o.max_nodes = 10;
  ASSERT_OK_AND_ASSIGN(DeformationGraph coarsest, BuildDeformationGraph(sphere, o));
  EXPECT_LE(coarsest.num_nodes(), 10);
  EXPECT_GT(coarsest.node_spacing_m, 0.3f);
  o.max_coarsenings = 0;
  EXPECT_EQ(BuildDeformationGraph(sphere, o).status().code(), StatusCode::kResourceExhausted);
}

TEST(BuildDeformationGraphTest, NodeGraphContainsEveryNodesEightNearest) {
  const TriangleMesh sphere = testing::MakeUvSphere(0.2f, 60, 120);
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(sphere, {}));
  ExpectValidGraph(g, sphere);
  const int n = g.num_nodes();
  for (int i = 0; i < n; ++i) {
    std::vector<std::pair<float, int>> d;
    for (int j = 0; j < n; ++j)
      if (j != i) d.push_back({(g.node_positions[j] - g.node_positions[i]).squaredNorm(), j});
    std::sort(d.begin(), d.end());
    const std::set<int> row(g.edge_targets.begin() + g.edge_offsets[i], g.edge_targets.begin() + g.edge_offsets[i + 1]);
    // The 7 nearest are unambiguous; the 8th may tie with the 9th.
    for (int s = 0; s < 7; ++s) EXPECT_TRUE(row.count(d[s].second)) << "node " << i << " misses NN " << s;
  }
}

// Shortest paths along the mesh's edges from `source` to every vertex: plain Dijkstra, unbounded.
std::vector<double> EdgePathLengths(const TriangleMesh& mesh, int source) {
  std::vector<std::vector<std::pair<int, double>>> links(mesh.vertices.size());
  for (const Eigen::Vector3i& t : mesh.triangles)
    for (int c = 0; c < 3; ++c) {
      const int a = t[c], b = t[(c + 1) % 3];
      const double len = (mesh.vertices[a].cast<double>() - mesh.vertices[b].cast<double>()).norm();
      links[a].push_back({b, len});
      links[b].push_back({a, len});
    }
  std::vector<double> dist(mesh.vertices.size(), std::numeric_limits<double>::infinity());
  std::set<std::pair<double, int>> queue{{0.0, source}};
  dist[source] = 0;
  while (!queue.empty()) {
    const auto [d, v] = *queue.begin();
    queue.erase(queue.begin());
    for (const auto& [w, len] : links[v])
      if (d + len < dist[w]) {
        queue.erase({dist[w], w});
        dist[w] = d + len;
        queue.insert({dist[w], w});
      }
  }
  return dist;
}

// A strip folded into a hairpin: two 30 cm legs 1.5 cm apart, joined by a half-cylinder at x = 0.3;
// one surface, 10 cm wide (y), vertices every ~4 mm along it.
TriangleMesh MakeHairpin() {
  const double leg = 0.3, r = 0.0075, pi = std::numbers::pi, length = 2 * leg + pi * r;
  const int rows = 160, cols = 26;
  TriangleMesh m;
  for (int i = 0; i < rows; ++i) {
    const double s = length * i / (rows - 1);
    double x, z;
    if (s < leg) {
      x = s, z = 0;
    } else if (s < leg + pi * r) {
      const double t = (s - leg) / r;
      x = leg + r * std::sin(t), z = r - r * std::cos(t);
    } else {
      x = leg - (s - leg - pi * r), z = 2 * r;
    }
    for (int j = 0; j < cols; ++j) m.vertices.emplace_back(float(x), float(0.1 * j / (cols - 1)), float(z));
  }
  for (int i = 0; i + 1 < rows; ++i)
    for (int j = 0; j + 1 < cols; ++j) {
      const int a = i * cols + j, b = a + cols;
      m.triangles.emplace_back(a, b, b + 1);
      m.triangles.emplace_back(a, b + 1, a + 1);
    }
  return m;
}

std::set<std::pair<int, int>> Edges(const DeformationGraph& g) {
  std::set<std::pair<int, int>> edges;
  for (int i = 0; i < g.num_nodes(); ++i)
    for (int e = g.edge_offsets[i]; e < g.edge_offsets[i + 1]; ++e) edges.insert({i, g.edge_targets[e]});
  return edges;
}

// Two parallel tubes 1.5 cm apart (an arm beside the torso, as separate surfaces), and a strip
// folded into a hairpin (one surface whose legs pass 1.5 cm apart): geodesic pruning keeps exactly
// the Euclidean graph's edges whose path along the mesh (an independent unbounded Dijkstra) is at
// most the ratio times the chord.
TEST(BuildDeformationGraphTest, GeodesicPruningDropsEdgesBetweenSurfacesThatOnlyPassNear) {
  const TriangleMesh torso = testing::MakeTube(0.05f, 0.0f, 0.4f, 41, 32);
  const TriangleMesh arm = testing::MakeTube(0.02f, 0.0f, 0.4f, 41, 16, Eigen::Vector3f(0.085f, 0, 0));
  const TriangleMesh apart = testing::Concatenate(torso, arm);
  BuildGraphOptions euclidean, pruned;
  pruned.max_geodesic_ratio = 2.0f;
  ASSERT_OK_AND_ASSIGN(DeformationGraph all, BuildDeformationGraph(apart, euclidean));
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(apart, pruned));
  ExpectValidGraph(g, apart);
  ASSERT_EQ(g.node_vertex, all.node_vertex);  // pruning changes the edges only
  const int torso_vertices = static_cast<int>(torso.vertices.size());
  auto on_torso = [&](const DeformationGraph& d, int node) { return d.node_vertex[node] < torso_vertices; };
  int crossing = 0;
  for (const auto& [i, j] : Edges(all)) crossing += on_torso(all, i) != on_torso(all, j);
  EXPECT_GT(crossing, 0) << "the Euclidean graph should join the tubes, or the test shows nothing";
  for (const auto& [i, j] : Edges(g)) EXPECT_EQ(on_torso(g, i), on_torso(g, j)) << "edge " << i << "-" << j;

  // The tubes, and one surface folded back on itself (a hairpin): every Euclidean edge against the
  // reference path lengths.
  for (const TriangleMesh& mesh : {apart, MakeHairpin()}) {
    ASSERT_OK_AND_ASSIGN(DeformationGraph a, BuildDeformationGraph(mesh, euclidean));
    ASSERT_OK_AND_ASSIGN(DeformationGraph p, BuildDeformationGraph(mesh, pruned));
    const std::set<std::pair<int, int>> kept = Edges(p), before = Edges(a);
    int dropped = 0;
    for (const auto& [i, j] : before) {
      const std::vector<double> dist = EdgePathLengths(mesh, a.node_vertex[i]);
      const double chord = (a.node_positions[j] - a.node_positions[i]).cast<double>().norm();
      const double path = dist[a.node_vertex[j]];
      // Ties at the bound (float against double) are not asserted.
      if (std::abs(path - 2.0 * chord) < 1e-5) continue;
      const bool expect_kept = path <= 2.0 * chord;
      // A node left with no edge gets its nearest node back (ExpectValidGraph).
      const bool isolated = p.edge_offsets[i + 1] - p.edge_offsets[i] == 1 || p.edge_offsets[j + 1] - p.edge_offsets[j] == 1;
      if (!expect_kept && isolated && kept.count({i, j})) continue;
      EXPECT_EQ(kept.count({i, j}) == 1, expect_kept) << "edge " << i << "-" << j << ": path " << path << " m, chord "
                                                      << chord << " m";
      dropped += !expect_kept;
    }
    EXPECT_GT(dropped, 0);
    for (const auto& e : kept) EXPECT_TRUE(before.count(e)) << "pruning added an edge";
  }
}

TEST(BuildDeformationGraphTest, SkinningTakesTheNearestNodesWithinThreeSigma) {
  const TriangleMesh tube = testing::MakeTube(0.1f, 0.0f, 0.5f, 60, 80);
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(tube, {}));
  ExpectValidGraph(g, tube);
  const float sigma = g.skin_sigma_m, radius = 3 * sigma;
  int fallbacks = 0;
  for (size_t v = 0; v < tube.vertices.size(); ++v) {
    std::vector<std::pair<float, int>> d;
    for (int k = 0; k < g.num_nodes(); ++k) d.push_back({(g.node_positions[k] - tube.vertices[v]).norm(), k});
    std::sort(d.begin(), d.end());
    std::vector<std::pair<int, float>> expected;
    for (int s = 0; s < kSkinNeighbours && s < static_cast<int>(d.size()) && d[s].first <= radius; ++s)
      expected.push_back({d[s].second, std::exp(-d[s].first * d[s].first / (2 * sigma * sigma))});
    if (expected.empty()) {
      expected.push_back({d[0].second, 1.0f});
      ++fallbacks;
    }
    float total = 0;
    for (const auto& e : expected) total += e.second;
    // Slot s holds a node at the s-th smallest distance (equidistant nodes may swap places).
    for (size_t s = 0; s < expected.size(); ++s) {
      const int k = g.vertex_nodes[v][s];
      ASSERT_GE(k, 0) << "vertex " << v << " slot " << s;
      EXPECT_NEAR((g.node_positions[k] - tube.vertices[v]).norm(), d[s].first, 1e-6f) << "vertex " << v << " slot " << s;
      EXPECT_NEAR(g.vertex_weights[v][s], expected[s].second / total, 1e-5f);
    }
    for (size_t s = expected.size(); s < kSkinNeighbours; ++s) EXPECT_EQ(g.vertex_nodes[v][s], -1);
  }
  EXPECT_LT(fallbacks, static_cast<int>(tube.vertices.size()) / 10);
}

TEST(BuildDeformationGraphTest, TinyMeshesGiveValidGraphs) {
  TriangleMesh one;
  one.vertices = {{0.1f, 0.2f, 0.3f}};
  ASSERT_OK_AND_ASSIGN(DeformationGraph g1, BuildDeformationGraph(one, {}));
  ExpectValidGraph(g1, one);
  EXPECT_EQ(g1.num_nodes(), 1);
  EXPECT_TRUE(g1.edge_targets.empty());
  EXPECT_EQ(g1.vertex_nodes[0][0], 0);
  EXPECT_EQ(g1.vertex_weights[0][0], 1.0f);
  EXPECT_EQ(g1.node_normals[0], Eigen::Vector3f::Zero());  // no normals, no triangles

  TriangleMesh tri;  // one triangle, three vertices 1 m apart: 3 sparse cubes → 3 nodes
  tri.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  tri.triangles = {{0, 1, 2}};
  ASSERT_OK_AND_ASSIGN(DeformationGraph g3, BuildDeformationGraph(tri, {}));
  ExpectValidGraph(g3, tri);
  EXPECT_EQ(g3.num_nodes(), 3);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(g3.edge_offsets[i + 1] - g3.edge_offsets[i], 2);
    EXPECT_NEAR(g3.node_normals[i].z(), 1.0f, 1e-6f);  // from the triangle
  }
}

TEST(BuildDeformationGraphTest, RejectsBadInput) {
  TriangleMesh empty;
  EXPECT_EQ(BuildDeformationGraph(empty, {}).status().code(), StatusCode::kInvalidArgument);
  TriangleMesh mesh = testing::MakeUvSphere(0.1f, 10, 20);
  mesh.vertices[3].y() = std::numeric_limits<float>::quiet_NaN();
  const Status nan = BuildDeformationGraph(mesh, {}).status();
  EXPECT_EQ(nan.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(nan.message().find("vertex 3"), std::string::npos) << nan.message();
  mesh = testing::MakeUvSphere(0.1f, 10, 20);
  // Each bad value of `field` is refused, and the message names the field.
  auto expect_refused = [&](float BuildGraphOptions::*field, const char* name, std::initializer_list<float> values) {
    for (float value : values) {
      BuildGraphOptions o;
      o.*field = value;
      const Status s = BuildDeformationGraph(mesh, o).status();
      EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << name << " = " << value;
      EXPECT_NE(s.message().find(name), std::string::npos) << s.message();
    }
  };
  expect_refused(&BuildGraphOptions::node_spacing_m, "node_spacing_m",
                 {0.0f, -0.04f, std::numeric_limits<float>::quiet_NaN()});
  expect_refused(&BuildGraphOptions::max_geodesic_ratio, "max_geodesic_ratio",
                 {0.5f, -1.0f, std::numeric_limits<float>::infinity()});
  TriangleMesh bad_index = mesh;
  bad_index.triangles[0][1] = static_cast<int>(mesh.vertices.size());
  EXPECT_EQ(BuildDeformationGraph(bad_index, {}).status().code(), StatusCode::kInvalidArgument);
  TriangleMesh bad_normals = mesh;
  bad_normals.normals.pop_back();
  EXPECT_EQ(BuildDeformationGraph(bad_normals, {}).status().code(), StatusCode::kInvalidArgument);
}

TEST(SkinPointsTest, EnlargedRadiusAndUnskinnedPoints) {
  const TriangleMesh sphere = testing::MakeUvSphere(0.2f, 40, 80);
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(sphere, {}));
  const float sigma = g.skin_sigma_m;
  // Points on the outward normal of node 0 at 0, 3.5σ and 10σ from it.
  const Eigen::Vector3f n0 = g.node_normals[0];
  const std::vector<Eigen::Vector3f> pts = {g.node_positions[0], g.node_positions[0] + 3.5f * sigma * n0,
                                            g.node_positions[0] + 10.0f * sigma * n0};
  std::vector<std::array<int32_t, kSkinNeighbours>> nodes;
  std::vector<std::array<float, kSkinNeighbours>> weights;
  ASSERT_OK(SkinPoints(g, pts, 0.0f, &nodes, &weights));
  ASSERT_EQ(nodes.size(), 3u);
  EXPECT_EQ(nodes[0][0], 0);
  EXPECT_EQ(nodes[2][0], -1) << "a far point must stay unskinned";
  const float radius_needed = [&] {
    float best = std::numeric_limits<float>::infinity();
    for (const auto& p : g.node_positions) best = std::min(best, (p - pts[1]).norm());
    return best;
  }();
  EXPECT_EQ(nodes[1][0] >= 0, radius_needed <= 3 * sigma);
  ASSERT_OK(SkinPoints(g, pts, 7.5f * sigma, &nodes, &weights));
  EXPECT_GE(nodes[1][0], 0);
  EXPECT_GE(nodes[2][0], 0) << "within 3σ + 7.5σ";
  for (int i = 0; i < 3; ++i) {
    float sum = 0;
    for (int s = 0; s < kSkinNeighbours; ++s) sum += weights[i][s];
    EXPECT_NEAR(sum, 1.0f, 1e-5f);
  }
  EXPECT_EQ(SkinPoints(g, pts, -1.0f, &nodes, &weights).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(SkinPoints(DeformationGraph{}, pts, 0.0f, &nodes, &weights).code(), StatusCode::kInvalidArgument);
  std::vector<Eigen::Vector3f> bad = pts;
  bad[1].x() = std::numeric_limits<float>::infinity();
  EXPECT_EQ(SkinPoints(g, bad, 0.0f, &nodes, &weights).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(SkinPoints(g, pts, 0.0f, nullptr, &weights).code(), StatusCode::kInvalidArgument);
}

TEST(BuildDeformationGraphTest, CesiumManRestPoseGivesAValidGraph) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<capture::Subject> subject,
                       capture::MakeSubject("cesiumman", testing::SourceDir()));
  const TriangleMesh mesh = subject->MeshAt(0.0);
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(mesh, {}));
  ExpectValidGraph(g, mesh);
  EXPECT_FLOAT_EQ(g.node_spacing_m, 0.04f);  // a 1.75 m person fits 4000 nodes at 4 cm
  EXPECT_GT(g.num_nodes(), 50);
  EXPECT_LE(g.num_nodes(), 4000);
}

}  // namespace
}  // namespace holocap::solver
