// Draco round trip of the stream's meshes: every vertex comes back within the quantisation
// bound, colours exactly, normals within the octahedral quantisation, and the same triangles; a
// textured mesh's corner UVs come back within the UV quantisation bound on every triangle.
#include "server/gateway/draco_mesh_codec.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <limits>
#include <map>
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

// WavyGrid with corner UVs: even triangles take a UV from their vertices' (x, z) in the left half
// of the atlas (shared across edges), odd ones the same shifted into the right half, so every
// interior vertex is on a seam between the two charts.
TriangleMesh TexturedGrid(int n) {
  TriangleMesh m = test_meshes::WavyGrid(n, 4);
  for (size_t f = 0; f < m.triangles.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3f& p = m.vertices[m.triangles[f][k]];
      m.corner_uvs.emplace_back(0.45f * (p.x() + 0.5f) + (f % 2 ? 0.5f : 0.02f), 0.1f + 0.8f * (p.z() + 0.5f));
    }
  m.texture = ColorImage(64, 32, Rgb8{10, 20, 30});
  return m;
}

TEST(DracoMeshCodecTest, TexturedRoundTripKeepsCornerUvs) {
  const TriangleMesh mesh = TexturedGrid(15);
  for (int bits : {10, 12}) {
    ASSERT_OK_AND_ASSIGN(const DracoMesh drc, EncodeDracoMesh(mesh, {.uv_bits = bits}));
    EXPECT_TRUE(drc.has_uvs);
    EXPECT_TRUE(drc.has_normals);
    EXPECT_FALSE(drc.has_colors) << "the atlas replaces vertex colour";
    ASSERT_OK_AND_ASSIGN(const TriangleMesh back, DecodeDracoMesh(drc.bytes));
    EXPECT_EQ(back.vertices.size(), drc.points);
    EXPECT_GT(back.vertices.size(), mesh.vertices.size()) << "seams split vertices";
    EXPECT_TRUE(back.colors.empty());
    EXPECT_EQ(back.normals.size(), back.vertices.size());
    ASSERT_EQ(back.triangles.size(), mesh.triangles.size());
    ASSERT_EQ(back.corner_uvs.size(), 3 * back.triangles.size());

    // Draco quantises a generic attribute over the largest component range: half a step.
    Eigen::Vector2f mn = mesh.corner_uvs[0], mx = mesh.corner_uvs[0];
    for (const Eigen::Vector2f& uv : mesh.corner_uvs) mn = mn.cwiseMin(uv), mx = mx.cwiseMax(uv);
    const float bound = 0.5f * (mx - mn).maxCoeff() / static_cast<float>((1 << bits) - 1) * 1.01f + 1e-6f;

    // Input triangles by their vertex triple (rotated so the smallest index leads).
    std::map<std::array<int, 3>, size_t> input_face;
    for (size_t f = 0; f < mesh.triangles.size(); ++f) {
      const Eigen::Vector3i& t = mesh.triangles[f];
      input_face[Canonical(t[0], t[1], t[2])] = f;
    }
    float worst = 0;
    std::set<size_t> matched;
    for (size_t f = 0; f < back.triangles.size(); ++f) {
      std::array<int, 3> v{};
      for (int k = 0; k < 3; ++k) {
        float d = 0;
        v[k] = Nearest(mesh, back.vertices[back.triangles[f][k]], &d);
      }
      const auto it = input_face.find(Canonical(v[0], v[1], v[2]));
      ASSERT_NE(it, input_face.end()) << "decoded triangle " << f << " is not an input triangle";
      matched.insert(it->second);
      for (int k = 0; k < 3; ++k) {  // the input corner with the same vertex
        int c = 0;
        while (mesh.triangles[it->second][c] != v[k]) ++c;
        const Eigen::Vector2f& want = mesh.corner_uvs[3 * it->second + c];
        const Eigen::Vector2f& got = back.corner_uvs[3 * f + k];
        worst = std::max(worst, (want - got).cwiseAbs().maxCoeff());
        EXPECT_LE((want - got).cwiseAbs().maxCoeff(), bound) << "triangle " << f << " corner " << k;
      }
    }
    EXPECT_EQ(matched.size(), mesh.triangles.size()) << "every input triangle decodes once";
    RecordProperty("uv_bits_" + std::to_string(bits) + "_worst_1e6", static_cast<int>(worst * 1e6f));
    EXPECT_LE(worst, bound) << bits << " bits";
  }

  // uv_bits 0: from the texture (64 × 32: 6 + 4 bits), under 1/32 texel of the 64-texel side.
  {
    ASSERT_OK_AND_ASSIGN(const DracoMesh drc, EncodeDracoMesh(mesh));
    ASSERT_OK_AND_ASSIGN(const TriangleMesh back, DecodeDracoMesh(drc.bytes));
    ASSERT_EQ(back.corner_uvs.size(), mesh.corner_uvs.size());
    float worst_texels = 0;
    for (size_t f = 0; f < back.triangles.size(); ++f) {
      // Nearest input corner by position and uv chart: the decoded uv's nearest input corner uv.
      for (int k = 0; k < 3; ++k) {
        float d = 0;
        const int v = Nearest(mesh, back.vertices[back.triangles[f][k]], &d);
        float best = std::numeric_limits<float>::max();
        for (size_t c = 0; c < mesh.corner_uvs.size(); ++c)
          if (mesh.triangles[c / 3][static_cast<int>(c % 3)] == v)
            best = std::min(best, (mesh.corner_uvs[c] - back.corner_uvs[3 * f + k]).cwiseAbs().maxCoeff());
        worst_texels = std::max(worst_texels, best * 64);
      }
    }
    EXPECT_LE(worst_texels, 1.0f / 32) << "auto uv_bits from the 64-texel texture";
    EXPECT_GT(worst_texels, 0.0f) << "quantised";
  }

  // Without uvs the same mesh streams vertex colour.
  ASSERT_OK_AND_ASSIGN(const DracoMesh plain, EncodeDracoMesh(mesh, {.uvs = false}));
  EXPECT_FALSE(plain.has_uvs);
  EXPECT_TRUE(plain.has_colors);
  ASSERT_OK_AND_ASSIGN(const TriangleMesh plain_back, DecodeDracoMesh(plain.bytes));
  EXPECT_TRUE(plain_back.corner_uvs.empty());
  EXPECT_EQ(plain_back.vertices.size(), mesh.vertices.size());
}

TEST(DracoMeshCodecTest, RejectsBadCornerUvs) {
  TriangleMesh short_uvs = TexturedGrid(5);
  short_uvs.corner_uvs.pop_back();
  EXPECT_EQ(EncodeDracoMesh(short_uvs).status().code(), StatusCode::kInvalidArgument);
  TriangleMesh nan = TexturedGrid(5);
  nan.corner_uvs[4].x() = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(EncodeDracoMesh(nan).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(EncodeDracoMesh(TexturedGrid(5), {.uv_bits = 31}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(EncodeDracoMesh(TexturedGrid(5), {.uv_bits = -1}).status().code(), StatusCode::kInvalidArgument);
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
