// ComputeHeatSkinning (solver/heat_skinning.h): against an independent Eigen reference (per-triangle
// cotangent assembly, SimplicialLDLT per node) on a sphere; detaching across a 1 cm gap between an
// "arm" and a "torso" that Euclidean skinning mixes; closeness to Euclidean weights on one smooth
// surface; non-manifold faces and isolated vertices; errors.
#include "solver/heat_skinning.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <iostream>
#include <map>
#include <memory>

#include "capture/simulator/subject.h"
#include "solver/build_graph.h"
#include "solver/graph_test_meshes.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

using fusion::DeformationGraph;
using fusion::kSkinNeighbours;

std::map<int, float> WeightMap(const DeformationGraph& g, int v) {
  std::map<int, float> m;
  for (int s = 0; s < kSkinNeighbours; ++s)
    if (g.vertex_nodes[v][s] >= 0) m[g.vertex_nodes[v][s]] += g.vertex_weights[v][s];
  return m;
}

void ExpectNormalised(const DeformationGraph& g) {
  for (int v = 0; v < g.num_vertices(); ++v) {
    float sum = 0;
    int used = 0;
    for (int s = 0; s < kSkinNeighbours; ++s) {
      if (g.vertex_nodes[v][s] < 0) continue;
      EXPECT_EQ(used, s) << "vertex " << v << ": used slots first";
      ++used;
      EXPECT_GE(g.vertex_weights[v][s], 0.0f);
      sum += g.vertex_weights[v][s];
    }
    ASSERT_GE(used, 1) << "vertex " << v;
    EXPECT_NEAR(sum, 1.0f, 1e-5f) << "vertex " << v;
  }
}

// Independent reference of §9: per-triangle cotangent assembly (no half-edge structure), Eigen
// sparse LDLT per node, the same detach ratio and renormalisation. Assumes no vertex detaches
// from all its nodes (checked by the caller through the report).
std::vector<std::map<int, double>> ReferenceHeatWeights(const TriangleMesh& mesh, const DeformationGraph& g,
                                                        double c, double detach_ratio) {
  const int nv = static_cast<int>(mesh.vertices.size());
  std::map<std::pair<int, int>, double> cot;  // (min, max) → ½ Σ cot
  std::vector<double> area(nv, 0.0);
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3d p[3] = {mesh.vertices[t[0]].cast<double>(), mesh.vertices[t[1]].cast<double>(),
                                  mesh.vertices[t[2]].cast<double>()};
    for (int k = 0; k < 3; ++k) {
      area[t[k]] += (p[1] - p[0]).cross(p[2] - p[0]).norm() / 6.0;
      const Eigen::Vector3d a = p[(k + 1) % 3] - p[k], b = p[(k + 2) % 3] - p[k];
      const int i = t[(k + 1) % 3], j = t[(k + 2) % 3];
      cot[{std::min(i, j), std::max(i, j)}] += 0.5 * a.dot(b) / a.cross(b).norm();
    }
  }
  double h = 0;
  for (const auto& [e, w] : cot) h += (mesh.vertices[e.first] - mesh.vertices[e.second]).cast<double>().norm();
  h /= cot.size();
  const double t = c * h * h;
  std::vector<std::vector<std::pair<int, double>>> nbr(nv);
  for (const auto& [e, w] : cot) {
    const double wc = std::max(0.0, w);
    nbr[e.first].push_back({e.second, wc});
    nbr[e.second].push_back({e.first, wc});
  }
  std::vector<std::map<int, double>> heat(nv);
  for (int i = 0; i < g.num_nodes(); ++i) {
    std::vector<int> s;
    std::map<int, int> local;
    for (int v = 0; v < nv; ++v)
      for (int k = 0; k < kSkinNeighbours; ++k)
        if (g.vertex_nodes[v][k] == i) {
          local[v] = static_cast<int>(s.size());
          s.push_back(v);
        }
    if (s.empty()) continue;
    std::vector<Eigen::Triplet<double>> trip;
    for (int r = 0; r < static_cast<int>(s.size()); ++r) {
      double diag = area[s[r]];
      for (const auto& [k, w] : nbr[s[r]]) {
        diag += t * w;
        if (local.count(k)) trip.push_back({r, local[k], -t * w});
      }
      trip.push_back({r, r, diag});
    }
    Eigen::SparseMatrix<double> a(s.size(), s.size());
    a.setFromTriplets(trip.begin(), trip.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(a);
    Eigen::VectorXd b = Eigen::VectorXd::Zero(s.size());
    b[local.at(g.node_vertex[i])] = 1.0;
    const Eigen::VectorXd w = ldlt.solve(b);
    const double peak = w.maxCoeff();
    for (int r = 0; r < static_cast<int>(s.size()); ++r)
      if (w[r] > 0 && w[r] >= detach_ratio * peak) heat[s[r]][i] = w[r];
  }
  for (auto& m : heat) {
    double total = 0;
    for (const auto& [k, w] : m) total += w;
    for (auto& [k, w] : m) w /= total;
  }
  return heat;
}

TEST(HeatSkinningTest, MatchesIndependentEigenReference) {
  const TriangleMesh sphere = testing::MakeUvSphere(0.1f, 24, 48);
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(sphere, {}));
  const std::vector<std::map<int, double>> expected = ReferenceHeatWeights(sphere, g, 4.0, 1e-4);
  HeatSkinningReport report;
  ASSERT_OK(ComputeHeatSkinning(sphere, {}, &g, &report));
  EXPECT_EQ(report.skipped_faces, 0);
  EXPECT_EQ(report.isolated_vertices, 0);
  ASSERT_EQ(report.fallback_vertices, 0);
  EXPECT_GT(report.temperature_m2, 0.0);
  ExpectNormalised(g);
  for (int v = 0; v < g.num_vertices(); ++v) {
    const std::map<int, float> got = WeightMap(g, v);
    ASSERT_EQ(got.size(), expected[v].size()) << "vertex " << v;
    for (const auto& [k, w] : expected[v]) {
      ASSERT_TRUE(got.count(k)) << "vertex " << v << " node " << k;
      EXPECT_NEAR(got.at(k), w, 1e-5) << "vertex " << v << " node " << k;
    }
  }
}

TEST(HeatSkinningTest, DetachesAnArmFromATorsoAcrossACentimetreGap) {
  // Torso: r = 12 cm around x = 0; arm: r = 4 cm around x = 17 cm: 1 cm of air between them.
  const TriangleMesh torso = testing::MakeTube(0.12f, 0.0f, 0.6f, 121, 150);
  const TriangleMesh arm = testing::MakeTube(0.04f, 0.0f, 0.6f, 121, 50, Eigen::Vector3f(0.17f, 0, 0));
  const TriangleMesh body = testing::Concatenate(torso, arm);
  const int torso_vertices = static_cast<int>(torso.vertices.size());
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(body, {}));
  auto cross_slots = [&](const DeformationGraph& graph) {
    int n = 0;
    for (int v = 0; v < graph.num_vertices(); ++v)
      for (int s = 0; s < kSkinNeighbours; ++s) {
        const int k = graph.vertex_nodes[v][s];
        if (k >= 0 && (v < torso_vertices) != (graph.node_vertex[k] < torso_vertices) && graph.vertex_weights[v][s] > 0)
          ++n;
      }
    return n;
  };
  const int euclidean_cross = cross_slots(g);
  EXPECT_GT(euclidean_cross, 100) << "Euclidean skinning should mix the arm and the torso";
  HeatSkinningReport report;
  ASSERT_OK(ComputeHeatSkinning(body, {}, &g, &report));
  ExpectNormalised(g);
  std::cout << "arm/torso: " << g.num_nodes() << " nodes, Euclidean cross-gap slots " << euclidean_cross
            << ", detached " << report.detached_slots << ", fallback vertices " << report.fallback_vertices << "\n";
  EXPECT_EQ(cross_slots(g), 0) << "heat skinning must not weigh a node across the gap";
  EXPECT_GE(report.detached_slots, euclidean_cross);
  EXPECT_EQ(report.skipped_faces, 0);
  EXPECT_EQ(report.isolated_vertices, 0);
}

TEST(HeatSkinningTest, StaysCloseToEuclideanOnOneSmoothSurface) {
  const TriangleMesh sphere = testing::MakeUvSphere(0.2f, 60, 120);
  ASSERT_OK_AND_ASSIGN(DeformationGraph euclidean, BuildDeformationGraph(sphere, {}));
  DeformationGraph heat = euclidean;
  HeatSkinningReport report;
  ASSERT_OK(ComputeHeatSkinning(sphere, {}, &heat, &report));
  ExpectNormalised(heat);
  EXPECT_EQ(report.fallback_vertices, 0);
  double l1_sum = 0, l1_max = 0;
  int same_dominant = 0;
  const int nv = heat.num_vertices();
  for (int v = 0; v < nv; ++v) {
    const std::map<int, float> e = WeightMap(euclidean, v), h = WeightMap(heat, v);
    double l1 = 0;
    for (const auto& [k, w] : e) l1 += std::abs(w - (h.count(k) ? h.at(k) : 0.0f));
    for (const auto& [k, w] : h) EXPECT_TRUE(e.count(k)) << "heat skinning only re-weights the Euclidean slots";
    l1_sum += l1;
    l1_max = std::max(l1_max, l1);
    same_dominant += heat.vertex_nodes[v][0] == euclidean.vertex_nodes[v][0] ? 1 : 0;
  }
  const double l1_mean = l1_sum / nv;
  RecordProperty("l1_mean", std::to_string(l1_mean));
  RecordProperty("l1_max", std::to_string(l1_max));
  std::cout << "heat vs Euclidean weights: mean L1 " << l1_mean << ", max L1 " << l1_max << ", same dominant node "
            << 100.0 * same_dominant / nv << " %, detached slots " << report.detached_slots << "\n";
  EXPECT_LT(l1_mean, 0.15);
  EXPECT_LT(l1_max, 0.7);
  EXPECT_GT(same_dominant, 0.9 * nv);
}

TEST(HeatSkinningTest, SkipsNonManifoldFacesAndKeepsIsolatedVerticesEuclidean) {
  TriangleMesh mesh = testing::MakeTube(0.1f, 0.0f, 0.3f, 31, 60);
  // A third face on an interior edge (complex edge) and a fin vertex used only by it.
  const Eigen::Vector3i edge_face = mesh.triangles[200];
  mesh.vertices.push_back(mesh.vertices[edge_face[0]] + Eigen::Vector3f(0.0f, 0.0f, 0.003f));
  mesh.normals.push_back(Eigen::Vector3f(0, 0, 1));
  const int fin = static_cast<int>(mesh.vertices.size()) - 1;
  mesh.triangles.push_back(Eigen::Vector3i(edge_face[0], edge_face[1], fin));
  mesh.triangles.push_back(Eigen::Vector3i(edge_face[1], edge_face[0], fin));
  mesh.triangles.push_back(Eigen::Vector3i(3, 3, 4));  // degenerate
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(mesh, {}));
  const DeformationGraph euclidean = g;
  HeatSkinningReport report;
  ASSERT_OK(ComputeHeatSkinning(mesh, {}, &g, &report));
  // Both fin faces reuse an interior half-edge (OpenMesh: complex edge), plus the degenerate one.
  EXPECT_EQ(report.skipped_faces, 3);
  EXPECT_EQ(report.isolated_vertices, 1);
  ExpectNormalised(g);
  EXPECT_EQ(g.vertex_nodes[fin], euclidean.vertex_nodes[fin]) << "an isolated vertex keeps its Euclidean weights";
  EXPECT_EQ(g.vertex_weights[fin], euclidean.vertex_weights[fin]);
}

TEST(HeatSkinningTest, WeldsUvSeamsInsteadOfDetachingAcrossThem) {
  // A tube whose wrap-around triangles use duplicates of the first vertex column (a UV seam).
  const int rows = 61, segments = 80;
  TriangleMesh tube = testing::MakeTube(0.1f, 0.0f, 0.3f, rows, segments);
  std::vector<int> duplicate(tube.vertices.size(), -1);
  for (int r = 0; r < rows; ++r) {
    duplicate[r * segments] = static_cast<int>(tube.vertices.size());
    tube.vertices.push_back(tube.vertices[r * segments]);
    tube.normals.push_back(tube.normals[r * segments]);
  }
  int seam_faces = 0;
  for (Eigen::Vector3i& t : tube.triangles) {
    bool last = false, first = false;
    for (int c = 0; c < 3; ++c) {
      last |= t[c] % segments == segments - 1;
      first |= t[c] % segments == 0;
    }
    if (!(last && first)) continue;
    ++seam_faces;
    for (int c = 0; c < 3; ++c)
      if (t[c] % segments == 0) t[c] = duplicate[t[c]];
  }
  ASSERT_EQ(seam_faces, 2 * (rows - 1));
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(tube, {}));
  HeatSkinningReport report;
  ASSERT_OK(ComputeHeatSkinning(tube, {}, &g, &report));
  ExpectNormalised(g);
  EXPECT_EQ(report.welded_vertices, rows);
  EXPECT_EQ(report.fallback_vertices, 0);
  EXPECT_EQ(report.detached_slots, 0) << "a seam must not detach the nodes on its other side";
  for (int r = 0; r < rows; ++r) {
    EXPECT_EQ(g.vertex_nodes[duplicate[r * segments]], g.vertex_nodes[r * segments]);
    EXPECT_EQ(g.vertex_weights[duplicate[r * segments]], g.vertex_weights[r * segments]);
  }
}

TEST(HeatSkinningTest, CesiumManRestPoseStaysNormalised) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<capture::Subject> subject,
                       capture::MakeSubject("cesiumman", testing::SourceDir()));
  const TriangleMesh mesh = subject->MeshAt(0.0);
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(mesh, {}));
  HeatSkinningReport report;
  ASSERT_OK(ComputeHeatSkinning(mesh, {}, &g, &report));
  ExpectNormalised(g);
  std::cout << "CesiumMan: " << mesh.vertices.size() << " vertices, " << g.num_nodes() << " nodes, skipped faces "
            << report.skipped_faces << ", isolated " << report.isolated_vertices << ", detached slots "
            << report.detached_slots << ", fallback vertices " << report.fallback_vertices << ", sourceless nodes "
            << report.sourceless_nodes << ", h " << report.mean_edge_length_m << " m\n";
  EXPECT_LT(report.fallback_vertices, static_cast<int>(mesh.vertices.size()) / 10);
}

TEST(HeatSkinningTest, RejectsBadInput) {
  const TriangleMesh sphere = testing::MakeUvSphere(0.1f, 12, 24);
  ASSERT_OK_AND_ASSIGN(DeformationGraph g, BuildDeformationGraph(sphere, {}));
  EXPECT_EQ(ComputeHeatSkinning(sphere, {}, nullptr).code(), StatusCode::kInvalidArgument);
  const TriangleMesh other = testing::MakeUvSphere(0.1f, 14, 24);
  EXPECT_EQ(ComputeHeatSkinning(other, {}, &g).code(), StatusCode::kInvalidArgument);
  HeatSkinningOptions bad;
  bad.temperature_scale = 0;
  EXPECT_EQ(ComputeHeatSkinning(sphere, bad, &g).code(), StatusCode::kInvalidArgument);
  bad = {};
  bad.detach_ratio = 1.5f;
  EXPECT_EQ(ComputeHeatSkinning(sphere, bad, &g).code(), StatusCode::kInvalidArgument);
  TriangleMesh bad_index = sphere;
  bad_index.triangles[0][0] = -1;
  EXPECT_EQ(ComputeHeatSkinning(bad_index, {}, &g).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::solver
