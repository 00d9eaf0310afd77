// WarpMesh / WarpPoints (solver/kernels/warp_mesh.cl) against the host reference warp of
// fusion/warp_field.h (fusion::WarpPoint / WarpNormal), on random warps; identity warps; unskinned
// points; DeviceWarpField round trips; argument errors.
#include "solver/warp_mesh.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

#include "core/se3.h"
#include "core_cl/core_cl_kernels.h"
#include "solver/build_graph.h"
#include "solver/graph_test_meshes.h"
#include "solver/solver_kernels.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

// Float device arithmetic on ~0.3 m coordinates: a few ulp, far below this.
constexpr float kPositionTolerance_m = 1e-5f;
constexpr float kNormalTolerance = 1e-5f;

class WarpMeshTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
    mesh_ = testing::MakeUvSphere(0.25f, 40, 80, Eigen::Vector3f(0.1f, 0.9f, -0.2f));
    ASSERT_OK_AND_ASSIGN(graph_, BuildDeformationGraph(mesh_, {}));
  }
  const cl::Context& ctx() const { return registry_->context(); }

  fusion::WarpField RandomWarp(std::mt19937* prng, float max_angle_rad, float max_translation_m) const {
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    fusion::WarpField w = fusion::WarpField::Identity(graph_.num_nodes());
    for (int k = 0; k < graph_.num_nodes(); ++k) {
      const Eigen::Vector3d axis = Eigen::Vector3d(u(*prng), u(*prng), u(*prng)).normalized();
      w.node_rotations[k] = So3Exp(axis * max_angle_rad * u(*prng)).cast<float>();
      w.node_translations[k] = (max_translation_m * Eigen::Vector3d(u(*prng), u(*prng), u(*prng))).cast<float>();
    }
    w.global = MakeTransform(Eigen::Vector3d(u(*prng), u(*prng), u(*prng)) * 0.6,
                             Eigen::Vector3d(u(*prng), u(*prng), u(*prng)) * 0.5);
    return w;
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
  TriangleMesh mesh_;
  fusion::DeformationGraph graph_;
};

TEST_F(WarpMeshTest, RandomWarpsMatchHostReference) {
  std::mt19937 prng(5);
  for (int trial = 0; trial < 3; ++trial) {
    const fusion::WarpField warp = RandomWarp(&prng, 0.6f, 0.05f);
    ASSERT_OK_AND_ASSIGN(TriangleMesh warped, WarpMesh(*registry_, mesh_, graph_, warp));
    ASSERT_EQ(warped.vertices.size(), mesh_.vertices.size());
    ASSERT_EQ(warped.normals.size(), mesh_.normals.size());
    EXPECT_EQ(warped.triangles, mesh_.triangles);
    float max_p = 0, max_n = 0, max_motion = 0;
    for (size_t v = 0; v < mesh_.vertices.size(); ++v) {
      const Eigen::Vector3f p = fusion::WarpPoint(graph_, warp, graph_.vertex_nodes[v], graph_.vertex_weights[v],
                                                  mesh_.vertices[v]);
      const Eigen::Vector3f n = fusion::WarpNormal(warp, graph_.vertex_nodes[v], graph_.vertex_weights[v],
                                                   mesh_.normals[v]);
      max_p = std::max(max_p, (warped.vertices[v] - p).norm());
      max_n = std::max(max_n, (warped.normals[v] - n).norm());
      max_motion = std::max(max_motion, (p - mesh_.vertices[v]).norm());
    }
    std::cout << "trial " << trial << ": max |device − host| position " << max_p << " m, normal " << max_n
              << ", max motion " << max_motion << " m\n";
    EXPECT_LT(max_p, kPositionTolerance_m) << "trial " << trial;
    EXPECT_LT(max_n, kNormalTolerance) << "trial " << trial;
    EXPECT_GT(max_motion, 0.05f) << "the warp must actually move the mesh";
  }
}

TEST_F(WarpMeshTest, IdentityWarpLeavesVerticesUnchanged) {
  ASSERT_OK_AND_ASSIGN(TriangleMesh warped,
                       WarpMesh(*registry_, mesh_, graph_, fusion::WarpField::Identity(graph_.num_nodes())));
  for (size_t v = 0; v < mesh_.vertices.size(); ++v) {
    EXPECT_LT((warped.vertices[v] - mesh_.vertices[v]).norm(), 1e-6f) << "vertex " << v;
    EXPECT_LT((warped.normals[v] - mesh_.normals[v]).norm(), 1e-6f) << "vertex " << v;
  }
}

TEST_F(WarpMeshTest, PointsWithoutNormalsAndUnskinnedPointsFollowTheReference) {
  std::mt19937 prng(9);
  const fusion::WarpField warp = RandomWarp(&prng, 0.4f, 0.03f);
  // Points near the surface (skinned) and far from it (unskinned: global motion only).
  std::vector<Eigen::Vector3f> points;
  std::uniform_real_distribution<float> u(-0.6f, 0.6f);
  for (int i = 0; i < 500; ++i) points.push_back(Eigen::Vector3f(0.1f, 0.9f, -0.2f) + Eigen::Vector3f(u(prng), u(prng), u(prng)));
  std::vector<std::array<int32_t, fusion::kSkinNeighbours>> nodes;
  std::vector<std::array<float, fusion::kSkinNeighbours>> weights;
  ASSERT_OK(SkinPoints(graph_, points, 0.025f, &nodes, &weights));
  int unskinned = 0;
  for (const auto& row : nodes) unskinned += row[0] < 0 ? 1 : 0;
  ASSERT_GT(unskinned, 10);
  ASSERT_LT(unskinned, 490);

  const int n = static_cast<int>(points.size());
  std::vector<cl::Float4> host(n), host_w(n);
  std::vector<cl_int4> host_ids(n);
  for (int i = 0; i < n; ++i) {
    host[i] = {points[i].x(), points[i].y(), points[i].z(), 1.0f};
    host_w[i] = {weights[i][0], weights[i][1], weights[i][2], weights[i][3]};
    for (int s = 0; s < 4; ++s) host_ids[i].s[s] = nodes[i][s];
  }
  ASSERT_OK_AND_ASSIGN(DeviceGraph dg, DeviceGraph::Upload(ctx(), graph_));
  ASSERT_OK_AND_ASSIGN(DeviceWarpField dw, DeviceWarpField::Upload(ctx(), warp));
  ASSERT_OK_AND_ASSIGN(auto in, cl::Buffer<cl::Float4>::Create(ctx(), n));
  ASSERT_OK_AND_ASSIGN(auto out, cl::Buffer<cl::Float4>::Create(ctx(), n));
  ASSERT_OK_AND_ASSIGN(auto ids, cl::Buffer<cl_int4>::Create(ctx(), n));
  ASSERT_OK_AND_ASSIGN(auto ws, cl::Buffer<cl::Float4>::Create(ctx(), n));
  ASSERT_OK(in.Write(ctx(), host));
  ASSERT_OK(ids.Write(ctx(), host_ids));
  ASSERT_OK(ws.Write(ctx(), host_w));
  ASSERT_OK(WarpPoints(*registry_, dg.node_positions, dw, ids, ws, in, nullptr, n, &out, nullptr));
  ASSERT_OK_AND_ASSIGN(const std::vector<cl::Float4> result, out.Download(ctx()));
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3f expected = fusion::WarpPoint(graph_, warp, nodes[i], weights[i], points[i]);
    EXPECT_LT((Eigen::Vector3f(result[i].x, result[i].y, result[i].z) - expected).norm(), kPositionTolerance_m)
        << "point " << i;
    EXPECT_EQ(result[i].w, 1.0f);
  }
}

TEST_F(WarpMeshTest, DeviceWarpFieldRoundTrips) {
  std::mt19937 prng(3);
  const fusion::WarpField warp = RandomWarp(&prng, 1.0f, 0.1f);
  ASSERT_OK_AND_ASSIGN(DeviceWarpField dw, DeviceWarpField::Upload(ctx(), warp));
  ASSERT_OK_AND_ASSIGN(fusion::WarpField back, dw.Download(ctx()));
  ASSERT_EQ(back.num_nodes(), warp.num_nodes());
  for (int k = 0; k < warp.num_nodes(); ++k) {
    EXPECT_EQ(back.node_rotations[k], warp.node_rotations[k]);
    EXPECT_EQ(back.node_translations[k], warp.node_translations[k]);
  }
  EXPECT_LT((back.global.matrix() - warp.global.matrix()).cwiseAbs().maxCoeff(), 1e-7);
}

TEST_F(WarpMeshTest, RejectsMismatchedInputs) {
  EXPECT_EQ(WarpMesh(*registry_, mesh_, graph_, fusion::WarpField::Identity(graph_.num_nodes() + 1)).status().code(),
            StatusCode::kInvalidArgument);
  TriangleMesh other = testing::MakeUvSphere(0.25f, 10, 20);
  EXPECT_EQ(WarpMesh(*registry_, other, graph_, fusion::WarpField::Identity(graph_.num_nodes())).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(DeviceGraph::Upload(ctx(), fusion::DeformationGraph{}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(DeviceWarpField::Create(ctx(), 0).status().code(), StatusCode::kInvalidArgument);
  ASSERT_OK_AND_ASSIGN(DeviceWarpField dw, DeviceWarpField::Create(ctx(), 3));
  EXPECT_EQ(dw.Write(ctx(), fusion::WarpField::Identity(4)).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::solver
