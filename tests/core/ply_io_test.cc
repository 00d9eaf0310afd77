#include "core/ply_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>

#include "support/test_env.h"

namespace holocap {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

// Bitwise equality of float vectors: exact round trip, -0.0 and NaN payloads included.
bool SameBits(const Eigen::Vector3f& a, const Eigen::Vector3f& b) { return std::memcmp(a.data(), b.data(), 12) == 0; }

TriangleMesh RandomMesh(std::mt19937* prng, int num_vertices, int num_triangles) {
  std::uniform_real_distribution<float> coord(-3.f, 3.f);
  std::uniform_int_distribution<int> index(0, num_vertices - 1);
  std::uniform_int_distribution<int> byte(0, 255);
  TriangleMesh mesh;
  for (int i = 0; i < num_vertices; ++i) {
    mesh.vertices.emplace_back(coord(*prng), coord(*prng), coord(*prng));
    mesh.normals.push_back(Eigen::Vector3f(coord(*prng), coord(*prng), coord(*prng)).normalized());
    mesh.colors.push_back(Rgb8{static_cast<uint8_t>(byte(*prng)), static_cast<uint8_t>(byte(*prng)),
                               static_cast<uint8_t>(byte(*prng))});
  }
  // Awkward floats must survive too.
  mesh.vertices[0] = Eigen::Vector3f(-0.0f, std::numeric_limits<float>::denorm_min(), 1e30f);
  mesh.vertices[1] = Eigen::Vector3f(std::nextafter(1.0f, 2.0f), -std::numeric_limits<float>::max(), 1e-30f);
  for (int f = 0; f < num_triangles; ++f) mesh.triangles.emplace_back(index(*prng), index(*prng), index(*prng));
  // Three triangles on one edge: non-manifold, which a half-edge mesh library would drop.
  mesh.triangles.emplace_back(0, 1, 2);
  mesh.triangles.emplace_back(1, 0, 3);
  mesh.triangles.emplace_back(0, 1, 4);
  return mesh;
}

void ExpectIdentical(const TriangleMesh& a, const TriangleMesh& b) {
  ASSERT_EQ(a.vertices.size(), b.vertices.size());
  ASSERT_EQ(a.normals.size(), b.normals.size());
  ASSERT_EQ(a.colors.size(), b.colors.size());
  ASSERT_EQ(a.triangles.size(), b.triangles.size());
  for (size_t i = 0; i < a.vertices.size(); ++i) ASSERT_TRUE(SameBits(a.vertices[i], b.vertices[i])) << "vertex " << i;
  for (size_t i = 0; i < a.normals.size(); ++i) ASSERT_TRUE(SameBits(a.normals[i], b.normals[i])) << "normal " << i;
  for (size_t i = 0; i < a.colors.size(); ++i) ASSERT_EQ(a.colors[i], b.colors[i]) << "colour " << i;
  for (size_t i = 0; i < a.triangles.size(); ++i) ASSERT_EQ(a.triangles[i], b.triangles[i]) << "triangle " << i;
}

// Reads "element <name> N" from a PLY header with plain string parsing (independent of ReadPly).
int64_t HeaderCount(const fs::path& path, const std::string& element) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  while (std::getline(in, line) && line.rfind("end_header", 0) != 0) {
    std::istringstream ss(line);
    std::string kw, name;
    int64_t n = -1;
    if (ss >> kw >> name >> n && kw == "element" && name == element) return n;
  }
  return -1;
}

TEST(PlyIoTest, BinaryRoundTripWithNormalsAndColoursIsBitExact) {
  testing::ScratchDir dir;
  std::mt19937 prng(11);
  const TriangleMesh mesh = RandomMesh(&prng, 500, 900);
  const std::string path = (dir / "m.ply").string();
  ASSERT_OK(WritePly(mesh, path));
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  ASSERT_OK_AND_ASSIGN(TriangleMesh back, ReadPly(path));
  ExpectIdentical(mesh, back);
  // Exact binary layout: float32 xyz + normals + uchar rgb per vertex, uchar 3 + 3 int32 per face.
  const std::string bytes = testing::ReadFile(path);
  const size_t body = 500 * (12 + 12 + 3) + mesh.triangles.size() * 13;
  ASSERT_GT(bytes.size(), body);
  EXPECT_THAT(bytes.substr(0, bytes.size() - body), HasSubstr("format binary_little_endian 1.0\n"));
  EXPECT_TRUE(bytes.substr(0, bytes.size() - body).ends_with("end_header\n"));
}

TEST(PlyIoTest, RoundTripWithoutOptionalAttributesAndOverwrites) {
  testing::ScratchDir dir;
  std::mt19937 prng(5);
  TriangleMesh mesh = RandomMesh(&prng, 50, 40);
  mesh.normals.clear();
  mesh.colors.clear();
  const std::string path = (dir / "m.ply").string();
  testing::WriteFile(path, "old contents");
  ASSERT_OK(WritePly(mesh, path));
  ASSERT_OK_AND_ASSIGN(TriangleMesh back, ReadPly(path));
  ExpectIdentical(mesh, back);
}

TEST(PlyIoTest, ReadsAsciiStanfordBunnyWithHeaderCounts) {
  const fs::path bunny = testing::SharedDataDir() / "3d-assets/scans/bun_zipper.ply";
  ASSERT_EQ(HeaderCount(bunny, "vertex"), 35947);
  ASSERT_EQ(HeaderCount(bunny, "face"), 69451);
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ReadPly(bunny.string()));
  EXPECT_EQ(mesh.num_vertices(), 35947u);
  EXPECT_EQ(mesh.num_triangles(), 69451u);
  EXPECT_TRUE(mesh.normals.empty());
  EXPECT_TRUE(mesh.colors.empty());
  // The first vertex line, parsed independently: "-0.0378297 0.12794 0.00447467 0.850855 0.5".
  std::ifstream in(bunny);
  std::string line;
  while (std::getline(in, line) && line != "end_header") {
  }
  std::getline(in, line);
  std::istringstream ss(line);
  float x, y, z;
  ss >> x >> y >> z;
  EXPECT_EQ(mesh.vertices[0], Eigen::Vector3f(x, y, z));
  // The last face line, "3 a b c", parsed independently.
  std::string last, cur;
  while (std::getline(in, cur))
    if (!cur.empty()) last = cur;
  std::istringstream fs_last(last);
  int n, a, b, c;
  fs_last >> n >> a >> b >> c;
  EXPECT_EQ(mesh.triangles.back(), Eigen::Vector3i(a, b, c));
}

TEST(PlyIoTest, BinaryBunnyMatchesAsciiBunny) {
  const fs::path bunny = testing::SharedDataDir() / "3d-assets/scans/bun_zipper.ply";
  ASSERT_OK_AND_ASSIGN(TriangleMesh ascii, ReadPly(bunny.string()));
  testing::ScratchDir dir;
  const std::string path = (dir / "bunny_binary.ply").string();
  ASSERT_OK(WritePly(ascii, path));
  EXPECT_EQ(HeaderCount(path, "vertex"), 35947);
  EXPECT_EQ(HeaderCount(path, "face"), 69451);
  ASSERT_OK_AND_ASSIGN(TriangleMesh binary, ReadPly(path));
  ExpectIdentical(ascii, binary);
}

// Draco's test data holds PLYs written by VCGLIB (MeshLab), with the same points as OBJ files.
std::vector<Eigen::Vector3f> ObjVertices(const fs::path& path) {
  std::vector<Eigen::Vector3f> v;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ss(line);
    std::string tag;
    float x, y, z;
    if (ss >> tag >> x >> y >> z && tag == "v") v.emplace_back(x, y, z);
  }
  return v;
}

TEST(PlyIoTest, ReadsBinaryPlyWrittenByMeshLab) {
  const fs::path dir = testing::SharedDataDir() / "draco-testdata";
  ASSERT_OK_AND_ASSIGN(TriangleMesh pos, ReadPly((dir / "point_cloud_test_pos.ply").string()));
  ASSERT_OK_AND_ASSIGN(TriangleMesh pos_norm, ReadPly((dir / "point_cloud_test_pos_norm.ply").string()));
  const std::vector<Eigen::Vector3f> obj = ObjVertices(dir / "point_cloud_test_pos.obj");
  ASSERT_EQ(static_cast<int64_t>(pos.num_vertices()), HeaderCount(dir / "point_cloud_test_pos.ply", "vertex"));
  ASSERT_EQ(pos.num_vertices(), obj.size());
  EXPECT_EQ(pos.num_triangles(), 0u);
  for (size_t i = 0; i < obj.size(); ++i) {
    EXPECT_LT((pos.vertices[i] - obj[i]).norm(), 1e-4f) << i;  // OBJ is printed with 6 decimals
    EXPECT_EQ(pos.vertices[i], pos_norm.vertices[i]) << i;
  }
  // Normals, decoded independently from the raw bytes at the end of the file (6 float32 per vertex).
  ASSERT_EQ(pos_norm.normals.size(), pos_norm.num_vertices());
  const std::string raw = testing::ReadFile(dir / "point_cloud_test_pos_norm.ply");
  const size_t body = raw.size() - pos_norm.num_vertices() * 24;
  for (size_t i = 0; i < pos_norm.num_vertices(); ++i) {
    Eigen::Vector3f n;
    std::memcpy(n.data(), raw.data() + body + i * 24 + 12, 12);
    EXPECT_TRUE(SameBits(n, pos_norm.normals[i])) << i;
  }
}

TEST(PlyIoTest, ReadsAsciiPlyWithExtraFaceListFromMeshLab) {
  const fs::path path = testing::SharedDataDir() / "draco-testdata/cube_att.ply";
  ASSERT_OK_AND_ASSIGN(TriangleMesh cube, ReadPly(path.string()));
  EXPECT_EQ(static_cast<int64_t>(cube.num_vertices()), HeaderCount(path, "vertex"));
  EXPECT_EQ(static_cast<int64_t>(cube.num_triangles()), HeaderCount(path, "face"));
  ASSERT_EQ(cube.normals.size(), cube.num_vertices());
  // A unit cube with outward normals: every face's geometric normal is ± an axis.
  for (const Eigen::Vector3i& t : cube.triangles) {
    const Eigen::Vector3f n =
        (cube.vertices[t[1]] - cube.vertices[t[0]]).cross(cube.vertices[t[2]] - cube.vertices[t[0]]);
    EXPECT_NEAR(n.cwiseAbs().maxCoeff(), 1.0f, 1e-6f);
    EXPECT_NEAR(n.cwiseAbs().sum(), 1.0f, 1e-6f);
  }
  for (const Eigen::Vector3f& v : cube.vertices) EXPECT_TRUE(((v.array() == 0) || (v.array() == 1)).all());
}

TEST(PlyIoTest, ReadsMixedTypesUnknownPropertiesAndTriangulatesQuads) {
  testing::ScratchDir dir;
  const std::string path = (dir / "quad.ply").string();
  testing::WriteFile(path,
                     "ply\nformat ascii 1.0\ncomment mixed\nelement vertex 5\nproperty double x\nproperty short "
                     "quality\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
                     "property uchar blue\nelement face 2\nproperty int flags\nproperty list int uint vertex_index\n"
                     "element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n"
                     "0 7 0 0 255 0 0\n1 7 0 0 0 255 0\n1 7 1 0 0 0 255\n0 7 1 0 1 2 3\n0.5 7 0.5 1 9 9 9\n"
                     "12 4 0 1 2 3\n0 5 0 1 2 3 4\n0 1\n");
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ReadPly(path));
  ASSERT_EQ(mesh.num_vertices(), 5u);
  EXPECT_EQ(mesh.vertices[4], Eigen::Vector3f(0.5f, 0.5f, 1.0f));
  ASSERT_EQ(mesh.colors.size(), 5u);
  EXPECT_EQ(mesh.colors[3], (Rgb8{1, 2, 3}));
  // Quad → 2 fan triangles, pentagon → 3.
  ASSERT_EQ(mesh.num_triangles(), 5u);
  EXPECT_EQ(mesh.triangles[0], Eigen::Vector3i(0, 1, 2));
  EXPECT_EQ(mesh.triangles[1], Eigen::Vector3i(0, 2, 3));
  EXPECT_EQ(mesh.triangles[4], Eigen::Vector3i(0, 3, 4));
}

// Builds a binary little-endian PLY by hand, with types the writer never uses.
TEST(PlyIoTest, ReadsBinaryWithDoubleAndIntCountTypes) {
  std::string body;
  auto put = [&](const auto& v) { body.append(reinterpret_cast<const char*>(&v), sizeof(v)); };
  const double xyz[4][3] = {{0, 0, 0}, {1.25, 0, 0}, {0, 2.5, 0}, {0.1, 0.2, 0.3}};
  for (int i = 0; i < 4; ++i) {
    put(xyz[i][0]);
    put(static_cast<uint32_t>(99));  // unknown property
    put(xyz[i][1]);
    put(xyz[i][2]);
  }
  put(static_cast<int32_t>(4));
  for (uint16_t idx : {0, 1, 2, 3}) put(idx);
  const std::string header =
      "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float64 x\nproperty uint id\n"
      "property float64 y\nproperty float64 z\nelement face 1\nproperty list int ushort vertex_indices\n"
      "end_header\n";
  testing::ScratchDir dir;
  const std::string path = (dir / "b.ply").string();
  testing::WriteFile(path, header + body);
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ReadPly(path));
  ASSERT_EQ(mesh.num_vertices(), 4u);
  for (int i = 0; i < 4; ++i)
    EXPECT_EQ(mesh.vertices[i], Eigen::Vector3d(xyz[i][0], xyz[i][1], xyz[i][2]).cast<float>());
  ASSERT_EQ(mesh.num_triangles(), 2u);
  EXPECT_EQ(mesh.triangles[1], Eigen::Vector3i(0, 2, 3));
}

TEST(PlyIoTest, TruncatedBinaryBodyIsDataLossWithCounts) {
  testing::ScratchDir dir;
  std::mt19937 prng(3);
  const TriangleMesh mesh = RandomMesh(&prng, 100, 60);
  const std::string path = (dir / "t.ply").string();
  ASSERT_OK(WritePly(mesh, path));
  const std::string bytes = testing::ReadFile(path);
  const size_t body = 100 * 27 + mesh.triangles.size() * 13;
  // Cut in the middle of the faces, then in the middle of the vertices.
  testing::WriteFile(path, bytes.substr(0, bytes.size() - body + 100 * 27 + 13 * 10 + 5));
  Result<TriangleMesh> r = ReadPly(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_THAT(r.status().message(), HasSubstr(path));
  EXPECT_THAT(r.status().message(), HasSubstr("expected 100 vertices and 63 faces, read 100 vertices and 10 faces"));
  testing::WriteFile(path, bytes.substr(0, bytes.size() - body + 27 * 42 + 1));
  r = ReadPly(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_THAT(r.status().message(), HasSubstr("read 42 vertices and 0 faces"));
}

TEST(PlyIoTest, TruncatedAsciiBodyIsDataLoss) {
  testing::ScratchDir dir;
  const std::string path = (dir / "t.ply").string();
  testing::WriteFile(path,
                     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float "
                     "z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n");
  Result<TriangleMesh> r = ReadPly(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_THAT(r.status().message(), HasSubstr("expected 3 vertices and 1 faces, read 2 vertices and 0 faces"));
}

struct BadHeaderCase {
  std::string header;
  int line;
  std::string field;
};

TEST(PlyIoTest, MalformedHeaderNamesFileLineAndField) {
  const std::vector<BadHeaderCase> cases = {
      {"plx\nformat ascii 1.0\nend_header\n", 1, "'ply'"},
      {"ply\nformat ascii 2.0\nend_header\n", 2, "version '2.0'"},
      {"ply\nformat text 1.0\nend_header\n", 2, "format 'text'"},
      {"ply\nformat ascii 1.0\nelement vertex 3\nproperty flot x\nend_header\n", 4, "property 'x': unknown type 'flot'"},
      {"ply\nformat ascii 1.0\nelement vertex many\nend_header\n", 3, "count 'many'"},
      {"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n", 3,
       "missing scalar property 'z'"},
      {"ply\nformat ascii 1.0\nelement vertex 1\nproperty list float int x\nend_header\n", 4, "list count type"},
      {"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
       "element face 0\nproperty int vertex_indices\nend_header\n", 7, "vertex_indices"},
      {"ply\nformat ascii 1.0\nbogus line\nend_header\n", 3, "unknown keyword 'bogus'"},
      {"ply\nformat ascii 1.0\nelement vertex 1\n", 3, "end_header"},
  };
  testing::ScratchDir dir;
  const std::string path = (dir / "bad.ply").string();
  for (const BadHeaderCase& c : cases) {
    testing::WriteFile(path, c.header);
    Result<TriangleMesh> r = ReadPly(path);
    ASSERT_FALSE(r.ok()) << c.header;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << c.header;
    EXPECT_THAT(r.status().message(), HasSubstr(path + ":" + std::to_string(c.line) + ":")) << c.header;
    EXPECT_THAT(r.status().message(), HasSubstr(c.field)) << c.header;
  }
}

TEST(PlyIoTest, BadBodyValuesAreInvalidArgumentWithLine) {
  testing::ScratchDir dir;
  const std::string path = (dir / "bad.ply").string();
  const std::string header =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  testing::WriteFile(path, header + "0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
  Result<TriangleMesh> r = ReadPly(path);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":13: face 0: vertex index 3 is out of range [0, 3)"));

  testing::WriteFile(path, header + "0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n");
  r = ReadPly(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":11: vertex 1: property 'y': not a number"));

  testing::WriteFile(path, header + "0 0 0\n1 0 0 5\n0 1 0\n3 0 1 2\n");
  r = ReadPly(path);
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr(path + ":11: vertex 1: more values"));
}

TEST(PlyIoTest, MissingFileIsNotFound) {
  testing::ScratchDir dir;
  Result<TriangleMesh> r = ReadPly((dir / "nope.ply").string());
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(r.status().message(), HasSubstr("nope.ply"));
}

TEST(PlyIoTest, FailedWriteIsDataLossAndLeavesNoTemporary) {
  testing::ScratchDir dir;
  // Tests run as root, so permissions do not stop the write: use a parent that is a regular file.
  testing::WriteFile(dir / "not_a_dir", "x");
  std::mt19937 prng(1);
  const TriangleMesh mesh = RandomMesh(&prng, 10, 5);
  const std::string path = (dir / "not_a_dir" / "m.ply").string();
  const Status s = WritePly(mesh, path);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_THAT(s.message(), HasSubstr(path));
  const Status s2 = WritePly(mesh, (dir / "missing_dir" / "m.ply").string());
  EXPECT_EQ(s2.code(), StatusCode::kDataLoss);
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
}

TEST(PlyIoTest, WriteRejectsInconsistentMesh) {
  testing::ScratchDir dir;
  std::mt19937 prng(2);
  TriangleMesh mesh = RandomMesh(&prng, 10, 5);
  mesh.normals.pop_back();
  EXPECT_EQ(WritePly(mesh, (dir / "a.ply").string()).code(), StatusCode::kInvalidArgument);
  mesh = RandomMesh(&prng, 10, 5);
  mesh.triangles.emplace_back(0, 1, 10);
  EXPECT_EQ(WritePly(mesh, (dir / "a.ply").string()).code(), StatusCode::kInvalidArgument);
  EXPECT_FALSE(fs::exists(dir / "a.ply"));
}

}  // namespace
}  // namespace holocap
