// server/cli/gltf_export.h: a .glb written by WriteGlb reads back through tinygltf's own loader with
// the same positions, normals, colours and triangles (an exact round trip: floats and bytes are
// stored as is).
#include "server/cli/gltf_export.h"

#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include <cstring>

#include "support/test_env.h"

namespace holocap::server {
namespace {

template <class T>
std::vector<T> Read(const tinygltf::Model& m, int accessor) {
  const tinygltf::Accessor& a = m.accessors[accessor];
  const tinygltf::BufferView& v = m.bufferViews[a.bufferView];
  const unsigned char* p = m.buffers[v.buffer].data.data() + v.byteOffset + a.byteOffset;
  std::vector<T> out(a.count);
  std::memcpy(out.data(), p, a.count * sizeof(T));
  return out;
}

TEST(GltfExportTest, RoundTripsThroughTinyGltf) {
  TriangleMesh mesh;
  for (int i = 0; i < 50; ++i) {
    mesh.vertices.push_back(Eigen::Vector3f(0.01f * i, std::sin(0.3f * i), -0.5f + 0.02f * i));
    mesh.normals.push_back(Eigen::Vector3f(0, 1, 0.1f * i).normalized());
    mesh.colors.push_back({static_cast<uint8_t>(5 * i), static_cast<uint8_t>(255 - i), 7});
  }
  for (int i = 0; i + 2 < 50; ++i) mesh.triangles.push_back({i, i + 1, i + 2});
  testing::ScratchDir dir("holocap-glb");
  const std::string path = (dir / "m.glb").string();
  ASSERT_OK(WriteGlb(mesh, path));

  tinygltf::Model m;
  tinygltf::TinyGLTF loader;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadBinaryFromFile(&m, &err, &warn, path)) << err;
  ASSERT_EQ(m.meshes.size(), 1u);
  const tinygltf::Primitive& prim = m.meshes[0].primitives.at(0);
  EXPECT_EQ(prim.mode, TINYGLTF_MODE_TRIANGLES);
  const auto pos = Read<Eigen::Vector3f>(m, prim.attributes.at("POSITION"));
  const auto nrm = Read<Eigen::Vector3f>(m, prim.attributes.at("NORMAL"));
  const auto col = Read<std::array<uint8_t, 4>>(m, prim.attributes.at("COLOR_0"));
  const auto idx = Read<uint32_t>(m, prim.indices);
  ASSERT_EQ(pos.size(), mesh.vertices.size());
  for (size_t i = 0; i < pos.size(); ++i) {
    EXPECT_EQ(pos[i], mesh.vertices[i]);
    EXPECT_EQ(nrm[i], mesh.normals[i]);
    EXPECT_EQ(col[i][0], mesh.colors[i].r);
    EXPECT_EQ(col[i][1], mesh.colors[i].g);
    EXPECT_EQ(col[i][2], mesh.colors[i].b);
  }
  ASSERT_EQ(idx.size(), 3 * mesh.triangles.size());
  for (size_t t = 0; t < mesh.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(idx[3 * t + k], static_cast<uint32_t>(mesh.triangles[t][k]));
  EXPECT_EQ(m.accessors[prim.attributes.at("POSITION")].minValues.size(), 3u);  // required by the spec

  EXPECT_EQ(WriteGlb(TriangleMesh{}, path).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::server
