// Draco round trip of the stream's meshes: every vertex comes back within the quantisation
// bound, colours exactly, normals within the octahedral quantisation, and the same triangles.
#include "server/gateway/draco_mesh_codec.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <limits>
#include <set>

#include "server/gateway_test_meshes.h"
#include "support/test_env.h"

namespace holocap::server {
namespace {

// Index of the input vertex nearest to p (brute force; the test meshes are small).
int Nearest(const TriangleMesh& m, const Eigen::Vector3f& p, float* distance) {
  int best = -1;
  float best_d = std::numeric_limits<float>::max();
  for (size_t i = 0; i < m.vertices.size(); ++i) {
    const float d = (m.vertices[i] - p).norm();
    if (d < best_d) best_d = d, best = static_cast<int>(i);
  }
  *distance = best_d;
  return best;
}

std::array<int, 3> Canonical(int a, int b, int c) {  // rotation keeps the winding
  if (b < a && b < c) return {b, c, a};
  if (c < a && c < b) return {c, a, b};
  return {a, b, c};
}

TEST(DracoMeshCodecTest, RoundTripWithinQuantisationError) {
  const TriangleMesh mesh = test_meshes::WavyGrid(21, 1);
  for (int bits : {11, 14}) {
    ASSERT_OK_AND_ASSIGN(const DracoMesh drc, EncodeDracoMesh(mesh, {.position_bits = bits}));
    EXPECT_TRUE(drc.has_normals);
    EXPECT_TRUE(drc.has_colors);
    EXPECT_EQ(drc.points, mesh.vertices.size());
    EXPECT_EQ(drc.faces, mesh.triangles.size());
    ASSERT_OK_AND_ASSIGN(const TriangleMesh back, DecodeDracoMesh(drc.bytes));
    ASSERT_EQ(back.vertices.size(), mesh.vertices.size());
    ASSERT_EQ(back.triangles.size(), mesh.triangles.size());
    ASSERT_EQ(back.colors.size(), mesh.colors.size());
    ASSERT_EQ(back.normals.size(), mesh.normals.size());

    // Draco quantises on the largest extent of the bounding box: half a step per axis.
    Eigen::Vector3f mn = mesh.vertices[0], mx = mesh.vertices[0];
    for (const Eigen::Vector3f& v : mesh.vertices) mn = mn.cwiseMin(v), mx = mx.cwiseMax(v);
    const float extent = (mx - mn).maxCoeff();
    const float bound = std::sqrt(3.0f) * 0.5f * extent / static_cast<float>((1 << bits) - 1) * 1.01f + 1e-6f;

    std::vector<int> to_input(back.vertices.size());
    std::set<int> used;
    float worst = 0;
    for (size_t i = 0; i < back.vertices.size(); ++i) {
      float d = 0;
      to_input[i] = Nearest(mesh, back.vertices[i], &d);
      worst = std::max(worst, d);
      used.insert(to_input[i]);
      EXPECT_EQ(back.colors[i], mesh.colors[to_input[i]]) << "vertex " << i;
      EXPECT_GT(back.normals[i].dot(mesh.normals[to_input[i]]), std::cos(3.0 * M_PI / 180)) << "vertex " << i;
    }
    EXPECT_LE(worst, bound) << bits << " bits";
    EXPECT_EQ(used.size(), mesh.vertices.size()) << "each input vertex decodes exactly once";

    std::set<std::array<int, 3>> in, out;
    for (const Eigen::Vector3i& t : mesh.triangles) in.insert(Canonical(t[0], t[1], t[2]));
    for (const Eigen::Vector3i& t : back.triangles)
      out.insert(Canonical(to_input[t[0]], to_input[t[1]], to_input[t[2]]));
    EXPECT_EQ(in, out) << "same triangles with the same winding";
  }
}

TEST(DracoMeshCodecTest, WithoutNormalsAndColours) {
  TriangleMesh mesh = test_meshes::WavyGrid(8, 2);
  mesh.normals.clear();
  ASSERT_OK_AND_ASSIGN(const DracoMesh drc, EncodeDracoMesh(mesh, {.colors = false}));
  EXPECT_FALSE(drc.has_normals);
  EXPECT_FALSE(drc.has_colors);
  ASSERT_OK_AND_ASSIGN(const TriangleMesh back, DecodeDracoMesh(drc.bytes));
  EXPECT_EQ(back.vertices.size(), mesh.vertices.size());
  EXPECT_TRUE(back.normals.empty());
  EXPECT_TRUE(back.colors.empty());
}

TEST(DracoMeshCodecTest, RejectsBadMeshesAndBytes) {
  const TriangleMesh good = test_meshes::WavyGrid(5, 3);
  EXPECT_EQ(EncodeDracoMesh(TriangleMesh{}).status().code(), StatusCode::kInvalidArgument);
  TriangleMesh nan = good;
  nan.vertices[7].y() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(EncodeDracoMesh(nan).status().code(), StatusCode::kInvalidArgument);
  TriangleMesh out_of_range = good;
  out_of_range.triangles[2][1] = static_cast<int>(good.vertices.size());
  EXPECT_EQ(EncodeDracoMesh(out_of_range).status().code(), StatusCode::kInvalidArgument);
  TriangleMesh short_colors = good;
  short_colors.colors.pop_back();
  EXPECT_EQ(EncodeDracoMesh(short_colors).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(EncodeDracoMesh(good, {.position_bits = 0}).status().code(), StatusCode::kInvalidArgument);

  ASSERT_OK_AND_ASSIGN(const DracoMesh drc, EncodeDracoMesh(good));
  EXPECT_FALSE(DecodeDracoMesh("").ok());
  EXPECT_FALSE(DecodeDracoMesh("not a draco buffer at all").ok());
  // Every truncation fails cleanly (no crash; ASan checks memory in the asan preset).
  int accepted = 0;
  for (size_t n = 0; n < drc.bytes.size(); n += 7) accepted += DecodeDracoMesh(drc.bytes.substr(0, n)).ok();
  EXPECT_EQ(accepted, 0);
}

}  // namespace
}  // namespace holocap::server
