// The textured writers and readers (atlas/glb_writer.h, obj_writer.h, obj_reader.h) and the
// simplifier (simplify_mesh.h): exact or quantisation-bounded round trips through independent
// decoders (Draco's own glTF decoder, OpenCV's PNG decoder), and decimation error bounds.
#include <draco/compression/decode.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <tuple>

#include "atlas/atlas_layout.h"
#include "atlas/glb_writer.h"
#include "atlas/obj_reader.h"
#include "atlas/obj_writer.h"
#include "atlas/simplify_mesh.h"
#include "core/mesh_distance.h"
#include "support/test_env.h"

namespace holocap::atlas {
namespace {

namespace fs = std::filesystem;

// A UV sphere of radius 0.3 m with vertex colours, normals, an atlas layout's UVs and a random
// texture: every attribute has to survive.
TriangleMesh TexturedSphere(int rings, int segments) {
  TriangleMesh m;
  for (int r = 0; r <= rings; ++r) {
    const double th = M_PI * r / rings;
    for (int s = 0; s < segments; ++s) {
      const double ph = 2 * M_PI * s / segments;
      const Eigen::Vector3f n(std::sin(th) * std::cos(ph), std::cos(th), std::sin(th) * std::sin(ph));
      m.vertices.push_back(0.3f * n + Eigen::Vector3f(0, 1, 0));
      m.normals.push_back(n);
      m.colors.push_back(Rgb8{static_cast<uint8_t>(r * 7), static_cast<uint8_t>(s * 5), 200});
    }
  }
  for (int r = 0; r < rings; ++r)
    for (int s = 0; s < segments; ++s) {
      const int a = r * segments + s, b = r * segments + (s + 1) % segments, c = a + segments, d = b + segments;
      if (r > 0) m.triangles.emplace_back(a, b, c);
      if (r < rings - 1) m.triangles.emplace_back(b, d, c);
    }
  auto layout = AtlasLayout::For(static_cast<int64_t>(m.triangles.size()), {});
  EXPECT_OK(layout.status());
  layout->CornerUvs(&m.corner_uvs);
  m.texture = ColorImage(layout->width, layout->height);
  std::mt19937 rng(3);
  for (size_t i = 0; i < m.texture.size(); ++i)
    m.texture.data()[i] = Rgb8{static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng())};
  return m;
}

fs::path TempDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("holocap_atlas_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// The GLB container is parsed here by hand (12-byte header, JSON chunk, BIN chunk) and the Draco
// buffer decoded with Draco's core decoder: not through draco::GltfDecoder, which runs libdraco's
// bundled copy of tinygltf (its symbols clash with Debian's libtinygltf, atlas/README.md).
struct Glb {
  nlohmann::json json;
  std::vector<uint8_t> bin;
};

Glb ParseGlb(const std::vector<uint8_t>& bytes) {
  Glb g;
  auto u32 = [&](size_t at) {
    uint32_t v;
    std::memcpy(&v, bytes.data() + at, 4);
    return v;
  };
  EXPECT_GE(bytes.size(), 20u);
  EXPECT_EQ(u32(0), 0x46546C67u);  // "glTF"
  EXPECT_EQ(u32(4), 2u);
  EXPECT_EQ(u32(8), bytes.size());
  size_t at = 12;
  while (at + 8 <= bytes.size()) {
    const uint32_t len = u32(at), type = u32(at + 4);
    if (type == 0x4E4F534Au) g.json = nlohmann::json::parse(bytes.begin() + at + 8, bytes.begin() + at + 8 + len);
    if (type == 0x004E4942u) g.bin.assign(bytes.begin() + at + 8, bytes.begin() + at + 8 + len);
    at += 8 + len;
  }
  return g;
}

std::vector<uint8_t> BufferViewBytes(const Glb& g, int view) {
  const nlohmann::json& bv = g.json["bufferViews"][view];
  const size_t offset = bv.value("byteOffset", 0), length = bv["byteLength"];
  return std::vector<uint8_t>(g.bin.begin() + offset, g.bin.begin() + offset + length);
}

TEST(GlbWriterTest, DracoRoundTripKeepsGeometryUvsAndTheExactTexture) {
  const TriangleMesh m = TexturedSphere(40, 60);
  ASSERT_OK_AND_ASSIGN(std::vector<uint8_t> bytes, EncodeDracoGlb(m, {}));
  const Glb g = ParseGlb(bytes);
  ASSERT_TRUE(g.json.is_object());
  // The extension is required (no uncompressed fallback), the material is matte.
  const auto& required = g.json["extensionsRequired"];
  EXPECT_NE(std::find(required.begin(), required.end(), "KHR_draco_mesh_compression"), required.end());
  const nlohmann::json& pbr = g.json["materials"][0]["pbrMetallicRoughness"];
  EXPECT_EQ(pbr.value("metallicFactor", 1.0), 0.0);
  EXPECT_EQ(pbr.value("roughnessFactor", 1.0), 1.0);
  ASSERT_TRUE(pbr.contains("baseColorTexture"));
  const nlohmann::json& prim = g.json["meshes"][0]["primitives"][0];
  const nlohmann::json& ext = prim["extensions"]["KHR_draco_mesh_compression"];
  ASSERT_TRUE(ext.contains("bufferView"));

  const std::vector<uint8_t> drc = BufferViewBytes(g, ext["bufferView"]);
  draco::DecoderBuffer buffer;
  buffer.Init(reinterpret_cast<const char*>(drc.data()), drc.size());
  draco::Decoder decoder;
  auto decoded = decoder.DecodeMeshFromBuffer(&buffer);
  ASSERT_TRUE(decoded.ok()) << decoded.status().error_msg_string();
  const std::unique_ptr<draco::Mesh>& dm = decoded.value();
  ASSERT_EQ(dm->num_faces(), m.triangles.size());
  const draco::PointAttribute* pos = dm->GetAttributeByUniqueId(ext["attributes"]["POSITION"]);
  const draco::PointAttribute* tex = dm->GetAttributeByUniqueId(ext["attributes"]["TEXCOORD_0"]);
  ASSERT_NE(pos, nullptr);
  ASSERT_NE(tex, nullptr);
  // Draco reorders faces: match each decoded face to ours by its centroid.
  std::map<std::tuple<int, int, int>, size_t> by_centroid;
  auto key = [](const Eigen::Vector3f& c) {
    return std::make_tuple(static_cast<int>(std::lround(c.x() * 2e3)), static_cast<int>(std::lround(c.y() * 2e3)),
                           static_cast<int>(std::lround(c.z() * 2e3)));
  };
  for (size_t f = 0; f < m.triangles.size(); ++f) {
    const Eigen::Vector3i& t = m.triangles[f];
    by_centroid[key((m.vertices[t[0]] + m.vertices[t[1]] + m.vertices[t[2]]) / 3)] = f;
  }
  double max_pos_err = 0, max_uv_err_texels = 0;
  size_t matched = 0;
  for (draco::FaceIndex fi(0); fi < dm->num_faces(); ++fi) {
    const auto& face = dm->face(fi);
    Eigen::Vector3f p[3];
    Eigen::Vector2f uv[3];
    for (int c = 0; c < 3; ++c) {
      pos->GetMappedValue(face[c], p[c].data());
      tex->GetMappedValue(face[c], uv[c].data());
    }
    auto it = by_centroid.find(key((p[0] + p[1] + p[2]) / 3));
    if (it == by_centroid.end()) continue;
    ++matched;
    const size_t f = it->second;
    for (int c = 0; c < 3; ++c) {
      // The decoded corner order may be rotated: take the corner with the nearest position.
      int best = 0;
      for (int k = 1; k < 3; ++k)
        if ((m.vertices[m.triangles[f][k]] - p[c]).norm() < (m.vertices[m.triangles[f][best]] - p[c]).norm()) best = k;
      max_pos_err = std::max<double>(max_pos_err, (m.vertices[m.triangles[f][best]] - p[c]).norm());
      const Eigen::Vector2f d = (m.corner_uvs[3 * f + best] - uv[c]).cwiseProduct(
          Eigen::Vector2f(static_cast<float>(m.texture.width()), static_cast<float>(m.texture.height())));
      max_uv_err_texels = std::max<double>(max_uv_err_texels, d.cwiseAbs().maxCoeff());
    }
  }
  std::printf("GLB: %zu bytes, %zu of %zu faces matched, max position error %.4f mm, max UV error %.4f texels\n",
              bytes.size(), matched, m.triangles.size(), 1e3 * max_pos_err, max_uv_err_texels);
  EXPECT_GE(matched, m.triangles.size() * 99 / 100);
  EXPECT_LE(max_pos_err, 0.6 / 16384);      // 14 bits over a 0.6 m box: a step is 0.037 mm
  EXPECT_LE(max_uv_err_texels, 1.0 / 16);   // inside the layout's 1/8-texel inset

  // The texture's PNG decodes to our atlas exactly.
  const int image = g.json["textures"][pbr["baseColorTexture"].value("index", 0)]["source"];
  EXPECT_EQ(g.json["images"][image]["mimeType"], "image/png");
  const std::vector<uint8_t> png = BufferViewBytes(g, g.json["images"][image]["bufferView"]);
  cv::Mat bgr = cv::imdecode(png, cv::IMREAD_COLOR);
  ASSERT_EQ(bgr.cols, m.texture.width());
  ASSERT_EQ(bgr.rows, m.texture.height());
  int64_t differ = 0;
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x) {
      const cv::Vec3b b = bgr.at<cv::Vec3b>(y, x);
      const Rgb8 a = m.texture.at(x, y);
      differ += a.r != b[2] || a.g != b[1] || a.b != b[0];
    }
  EXPECT_EQ(differ, 0);
  // Sampler: LINEAR both ways (no mip-maps across squares), clamped.
  const nlohmann::json& tex_json = g.json["textures"][pbr["baseColorTexture"].value("index", 0)];
  if (tex_json.contains("sampler")) {
    const nlohmann::json& sampler = g.json["samplers"][tex_json["sampler"].get<int>()];
    EXPECT_EQ(sampler.value("minFilter", 0), 9729);
    EXPECT_EQ(sampler.value("magFilter", 0), 9729);
  } else {
    ADD_FAILURE() << "no sampler: viewers would default to mip-mapped minification";
  }
}

// A triangle with two corners at one position (the same vertex, or a duplicate vertex at equal
// coordinates) is removed, the others keep their order and corner UVs, and the GLB then decodes to
// exactly the triangles the mesh has.
TEST(GlbWriterTest, CollapsedTrianglesAreDroppedSoTheGlbDecodesToTheMeshCount) {
  TriangleMesh m = TexturedSphere(20, 30);
  const size_t n = m.triangles.size();
  const TriangleMesh original = m;
  const int a = m.triangles[0][0], b = m.triangles[0][1];
  m.vertices.push_back(m.vertices[a]);  // a duplicate of vertex a at bitwise equal coordinates
  if (!m.normals.empty()) m.normals.push_back(m.normals[a]);
  if (!m.colors.empty()) m.colors.push_back(m.colors[a]);
  const int dup = static_cast<int>(m.vertices.size()) - 1;
  m.triangles.insert(m.triangles.begin() + 5, Eigen::Vector3i(a, dup, b));
  m.corner_uvs.insert(m.corner_uvs.begin() + 15, {m.corner_uvs[0], m.corner_uvs[0], m.corner_uvs[1]});
  m.triangles.emplace_back(b, b, a);
  m.corner_uvs.insert(m.corner_uvs.end(), {m.corner_uvs[1], m.corner_uvs[1], m.corner_uvs[0]});
  ASSERT_TRUE(m.textured());
  EXPECT_EQ(DropCollapsedTriangles(&m), 2);
  ASSERT_EQ(m.triangles.size(), n);
  ASSERT_EQ(m.corner_uvs.size(), 3 * n);
  for (size_t f = 0; f < n; ++f) {
    ASSERT_EQ(m.triangles[f], original.triangles[f]) << f;
    for (int k = 0; k < 3; ++k) ASSERT_EQ(m.corner_uvs[3 * f + k], original.corner_uvs[3 * f + k]);
  }
  EXPECT_EQ(DropCollapsedTriangles(&m), 0);

  ASSERT_OK_AND_ASSIGN(std::vector<uint8_t> bytes, EncodeDracoGlb(m, {}));
  const Glb g = ParseGlb(bytes);
  const std::vector<uint8_t> drc =
      BufferViewBytes(g, g.json["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["bufferView"]);
  draco::DecoderBuffer buffer;
  buffer.Init(reinterpret_cast<const char*>(drc.data()), drc.size());
  draco::Decoder decoder;
  auto decoded = decoder.DecodeMeshFromBuffer(&buffer);
  ASSERT_TRUE(decoded.ok()) << decoded.status().error_msg_string();
  EXPECT_EQ(decoded.value()->num_faces(), n);
}

TEST(GlbWriterTest, RejectsInconsistentMeshes) {
  TriangleMesh m = TexturedSphere(6, 8);
  m.corner_uvs.pop_back();
  auto r = EncodeDracoGlb(m, {});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_FALSE(EncodeDracoGlb(TriangleMesh{}, {}).ok());
  EXPECT_FALSE(EncodeDracoGlb(TexturedSphere(6, 8), {.compression_level = 11}).ok());
}

TEST(ObjWriterTest, RoundTripsThroughTheReader) {
  const TriangleMesh m = TexturedSphere(20, 30);
  const fs::path dir = TempDir("obj");
  ASSERT_OK(WriteTexturedObj(m, (dir / "000007.obj").string()));
  EXPECT_TRUE(fs::exists(dir / "000007.mtl"));
  EXPECT_TRUE(fs::exists(dir / "000007.png"));
  ASSERT_OK_AND_ASSIGN(TriangleMesh r, ReadTexturedObj((dir / "000007.obj").string()));
  ASSERT_EQ(r.triangles, m.triangles);
  ASSERT_EQ(r.vertices.size(), m.vertices.size());
  ASSERT_TRUE(r.textured());
  ASSERT_EQ(r.colors.size(), m.colors.size());
  ASSERT_EQ(r.normals.size(), m.normals.size());
  for (size_t i = 0; i < m.vertices.size(); ++i) {
    EXPECT_LE((r.vertices[i] - m.vertices[i]).norm(), 1e-6f);
    EXPECT_LE((r.normals[i] - m.normals[i]).norm(), 1e-4f);
    EXPECT_EQ(r.colors[i], m.colors[i]);
  }
  for (size_t i = 0; i < m.corner_uvs.size(); ++i) EXPECT_LE((r.corner_uvs[i] - m.corner_uvs[i]).norm(), 1e-6f);
  EXPECT_EQ(r.texture.pixels(), m.texture.pixels());
  fs::remove_all(dir);
}

TEST(ObjReaderTest, MalformedFilesNameTheLine) {
  const fs::path dir = TempDir("objbad");
  const std::string path = (dir / "bad.obj").string();
  std::ofstream(path) << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n";
  auto r = ReadTexturedObj(path);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("bad.obj:4"), std::string::npos) << r.status().message();
  std::ofstream(path) << "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3 4\n";
  r = ReadTexturedObj(path);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("triangulate"), std::string::npos) << r.status().message();
  std::ofstream(path) << "mtllib missing.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\n";
  r = ReadTexturedObj(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("missing.mtl"), std::string::npos) << r.status().message();
  fs::remove_all(dir);
}

TEST(SimplifyMeshTest, MeetsTheBudgetAndStaysOnTheSurface) {
  TriangleMesh m = TexturedSphere(120, 180);  // 42 960 triangles
  m.corner_uvs.clear();
  m.texture = ColorImage();
  const TriangleMesh original = m;
  SimplifyReport report;
  ASSERT_OK(SimplifyMesh(5000, &m, &report));
  EXPECT_EQ(report.input_triangles, static_cast<int64_t>(original.triangles.size()));
  EXPECT_LE(report.output_triangles, 5000);
  EXPECT_GE(report.output_triangles, 4900);
  EXPECT_EQ(report.dropped_non_manifold, 0);
  EXPECT_EQ(m.colors.size(), m.vertices.size());
  EXPECT_EQ(m.normals.size(), m.vertices.size());
  // Every kept vertex is an original vertex (half-edge collapses), so it lies on the sphere; the
  // triangle centroids sag inside by at most the chord's sagitta.
  double max_sag = 0;
  for (const Eigen::Vector3i& t : m.triangles) {
    const Eigen::Vector3f c = (m.vertices[t[0]] + m.vertices[t[1]] + m.vertices[t[2]]) / 3;
    max_sag = std::max<double>(max_sag, 0.3 - (c - Eigen::Vector3f(0, 1, 0)).norm());
  }
  std::printf("simplified %lld -> %lld triangles, max centroid sag %.2f mm\n",
              static_cast<long long>(report.input_triangles), static_cast<long long>(report.output_triangles),
              1e3 * max_sag);
  EXPECT_LE(max_sag, 0.004);
  // Orientation kept: normals still point outwards.
  for (size_t i = 0; i < m.vertices.size(); ++i)
    EXPECT_GT(m.normals[i].dot((m.vertices[i] - Eigen::Vector3f(0, 1, 0)).normalized()), 0.9f);
  // A mesh within budget is untouched.
  TriangleMesh small = original;
  ASSERT_OK(SimplifyMesh(100000, &small));
  EXPECT_EQ(small.triangles, original.triangles);
  EXPECT_FALSE(SimplifyMesh(3, &small).ok());
}

}  // namespace
}  // namespace holocap::atlas
