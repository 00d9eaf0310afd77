// Subjects: glTF skinning and animation, placement on the stage, fixed topology, MD2 and the
// procedural motions that stress trackers.
#include "capture/simulator/subject.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "capture/simulator/gltf_subject.h"
#include "capture/simulator/md2_subject.h"
#include "capture/simulator/mesh_subject.h"
#include "tests/simulator/textured_square.h"
#include "tests/support/test_env.h"

namespace holocap::capture {
namespace {

std::filesystem::path Assets() { return testing::SharedDataDir() / "3d-assets"; }

std::unique_ptr<Subject> CesiumMan() {
  auto s = MakeSubject("cesiumman", testing::SourceDir());
  EXPECT_TRUE(s.ok()) << s.status().ToString();
  return s.ok() ? std::move(s).value() : nullptr;
}

// Bounding box of positions.
std::pair<Eigen::Vector3f, Eigen::Vector3f> Bounds(const std::vector<Eigen::Vector3f>& v) {
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(1e9f), hi = -lo;
  for (const auto& p : v) { lo = lo.cwiseMin(p); hi = hi.cwiseMax(p); }
  return {lo, hi};
}

// Largest vertex speed (m/s) between frames f and f+1 at `fps` over [0, duration).
double MaxSpeed(const Subject& s, double fps, double duration_s) {
  double best = 0;
  std::vector<Eigen::Vector3f> a, b;
  for (int f = 0; f < duration_s * fps; ++f) {
    s.PositionsAt(f / fps, &a);
    s.PositionsAt((f + 1) / fps, &b);
    for (size_t i = 0; i < a.size(); ++i) best = std::max<double>(best, (b[i] - a[i]).norm() * fps);
  }
  return best;
}

TEST(SubjectTest, TextureFootprintAveragesTheTexelsItCovers) {
  // Level L of the pyramid, sampled at one of its texel centres with a footprint of 2^L texels,
  // is the plain mean of the 2^L × 2^L level-0 texels under it (within the rounding of L halvings).
  std::mt19937 rng(3);
  ColorImage tex(64, 64);
  for (Rgb8& p : tex.pixels()) p = {static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng())};
  const auto square = TexturedSquareForTest(tex);
  for (int level = 0; level <= 4; ++level) {
    const int n = 1 << level;
    double worst = 0;
    for (int j = 0; j < 64 / n; j += 3)
      for (int i = 0; i < 64 / n; i += 5) {
        const Eigen::Vector2f uv((i + 0.5f) * n / 64, (j + 0.5f) * n / 64);
        Eigen::Vector3f mean = Eigen::Vector3f::Zero();
        for (int y = j * n; y < (j + 1) * n; ++y)
          for (int x = i * n; x < (i + 1) * n; ++x) mean += Eigen::Vector3f(tex.at(x, y).r, tex.at(x, y).g, tex.at(x, y).b);
        mean /= static_cast<float>(n * n);
        worst = std::max<double>(worst, (square->SampleTexture(uv, static_cast<float>(n)) - mean).cwiseAbs().maxCoeff());
      }
    EXPECT_LE(worst, 0.5 * level + 1e-3) << "level " << level;
  }
  // At or below one texel per pixel: the bilinear lookup.
  const Eigen::Vector2f uv(0.3f, 0.7f);
  EXPECT_EQ(square->SampleTexture(uv, 0.5f), square->SampleTexture(uv));
  EXPECT_EQ(square->SampleTexture(uv, 1.0f), square->SampleTexture(uv));
}

TEST(SubjectTest, AnisotropicFootprintFiltersOnlyAlongItsLongAxis) {
  // A texture that varies only down (one random colour per row): a footprint 16 texels wide and
  // 1 tall covers texels of a single row, so its true mean is that row's colour. The isotropic
  // lookup blurs 16 rows into it; the anisotropic one must not.
  std::mt19937 rng(5);
  ColorImage tex(64, 64);
  for (int y = 0; y < 64; ++y) {
    const Rgb8 c{static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng())};
    for (int x = 0; x < 64; ++x) tex.at(x, y) = c;
  }
  const auto square = TexturedSquareForTest(tex);
  double worst_aniso = 0, worst_iso = 0;
  for (int j = 0; j < 64; ++j) {
    const Eigen::Vector2f uv(0.5f, (j + 0.5f) / 64);
    const Eigen::Vector3f truth(tex.at(0, j).r, tex.at(0, j).g, tex.at(0, j).b);
    const Eigen::Vector3f aniso = square->SampleTexture(uv, Eigen::Vector2f(16, 0), Eigen::Vector2f(0, 1));
    const Eigen::Vector3f iso = square->SampleTexture(uv, 16.0f);
    worst_aniso = std::max<double>(worst_aniso, (aniso - truth).cwiseAbs().maxCoeff());
    worst_iso = std::max<double>(worst_iso, (iso - truth).cwiseAbs().maxCoeff());
  }
  EXPECT_LE(worst_aniso, 1e-3);
  EXPECT_GT(worst_iso, 20.0);  // what the isotropic filter got wrong (random rows: ~100 levels)
  // A round footprint is the isotropic lookup; one under a texel is the bilinear one.
  for (const Eigen::Vector2f& uv : {Eigen::Vector2f(0.3f, 0.7f), Eigen::Vector2f(0.61f, 0.12f)}) {
    EXPECT_EQ(square->SampleTexture(uv, Eigen::Vector2f(0, 4), Eigen::Vector2f(4, 0)), square->SampleTexture(uv, 4.0f));
    EXPECT_EQ(square->SampleTexture(uv, Eigen::Vector2f(0.5f, 0), Eigen::Vector2f(0, 0.7f)), square->SampleTexture(uv));
  }
}

TEST(GltfSubjectTest, CesiumManIsHumanSizedAndStandsOnTheFloor) {
  auto s = CesiumMan();
  ASSERT_NE(s, nullptr);
  EXPECT_EQ(s->num_vertices(), 3273u);
  EXPECT_EQ(s->triangles().size(), 4672u);
  EXPECT_GT(s->duration_s(), 0.5);
  ASSERT_FALSE(s->texture().empty());
  for (double t : {0.0, 0.4, 1.1}) {
    std::vector<Eigen::Vector3f> v;
    s->PositionsAt(t, &v);
    const auto [lo, hi] = Bounds(v);
    const float height = hi.y() - lo.y();
    EXPECT_GE(height, 1.6f) << "t=" << t;
    EXPECT_LE(height, 1.9f) << "t=" << t;
    EXPECT_NEAR(lo.y(), 0.0f, 0.03f) << "feet on the floor at t=" << t;
    EXPECT_LT(std::abs(0.5f * (lo.x() + hi.x())), 0.3f);
    EXPECT_LT(std::abs(0.5f * (lo.z() + hi.z())), 0.3f);
  }
}

TEST(GltfSubjectTest, VertexCountAndOrderAreFixedOverTime) {
  auto s = CesiumMan();
  ASSERT_NE(s, nullptr);
  // Vertex i is a material point: between 30 fps frames it moves continuously (well under the
  // body's size), its colour never changes, and the topology is the same object.
  const TriangleMesh m0 = s->MeshAt(0);
  TriangleMesh prev = m0;
  double max_step = 0;
  for (int f = 1; f <= 60; ++f) {
    const TriangleMesh m = s->MeshAt(f / 30.0);
    ASSERT_EQ(m.vertices.size(), m0.vertices.size());
    ASSERT_EQ(m.triangles, m0.triangles);
    ASSERT_EQ(m.colors, m0.colors);
    for (size_t i = 0; i < m.vertices.size(); ++i) max_step = std::max<double>(max_step, (m.vertices[i] - prev.vertices[i]).norm());
    prev = m;
  }
  EXPECT_LT(max_step, 0.15) << "a vertex jumped: the order is not stable";
  EXPECT_GT(max_step, 0.005) << "the walk does not move";
}

TEST(GltfSubjectTest, BindPoseSkinningReproducesTheUnskinnedMesh) {
  ASSERT_OK_AND_ASSIGN(auto s, GltfSubject::Load(testing::SourceDir() / "configs/subjects/cesiumman/CesiumMan.glb"));
  std::vector<Eigen::Vector3f> posed;
  s->PosedPositions(s->BindPoseNodeGlobals(), &posed);
  ASSERT_EQ(posed.size(), s->unskinned_positions().size());
  double worst = 0;
  for (size_t i = 0; i < posed.size(); ++i) worst = std::max<double>(worst, (posed[i] - s->unskinned_positions()[i]).norm());
  EXPECT_LT(worst, 1e-5);
  // And the walk is not the bind pose.
  s->PosedPositions(s->NodeGlobalsAt(0.5), &posed);
  worst = 0;
  for (size_t i = 0; i < posed.size(); ++i) worst = std::max<double>(worst, (posed[i] - s->unskinned_positions()[i]).norm());
  EXPECT_GT(worst, 0.05);
}

TEST(GltfSubjectTest, SimpleSkinFollowsItsJointsAsTheFileDefines) {
  // simple_skin.gltf: a strip from y = 0 to y = 2; joint 0 (node 1) at (0, 1, 0), joint 1 (node 2)
  // its child, rotating about z; both inverse bind matrices translate by (-0.5, -1, 0), so the
  // rest pose is not the bind pose: joint-0-only vertices (the bottom row, y = 0) sit at
  // v + (-0.5, 0, 0) at every time, and joint-1-only vertices (the top row, y = 2) keep their
  // distance |v - (0.5, 1, 0)| to the rotating joint at (0, 1, 0).
  ASSERT_OK_AND_ASSIGN(auto s, GltfSubject::Load(Assets() / "simple_skin.gltf"));
  std::vector<Eigen::Vector3f> posed;
  s->PosedPositions(s->BindPoseNodeGlobals(), &posed);
  for (size_t i = 0; i < posed.size(); ++i) EXPECT_LT((posed[i] - s->unskinned_positions()[i]).norm(), 1e-6);
  ASSERT_GT(s->duration_s(), 0);
  double top_moved = 0;
  int bottom = 0, top = 0;
  for (double t = 0; t < s->duration_s(); t += 0.25) {
    s->PosedPositions(s->NodeGlobalsAt(t), &posed);
    for (size_t i = 0; i < posed.size(); ++i) {
      const Eigen::Vector3f& p0 = s->unskinned_positions()[i];
      if (p0.y() < 1e-6) {
        ++bottom;
        EXPECT_LT((posed[i] - (p0 + Eigen::Vector3f(-0.5f, 0, 0))).norm(), 1e-5);
      } else if (p0.y() > 2 - 1e-6) {
        ++top;
        EXPECT_NEAR((posed[i] - Eigen::Vector3f(0, 1, 0)).norm(), (p0 - Eigen::Vector3f(0.5f, 1, 0)).norm(), 1e-5);
        top_moved = std::max<double>(top_moved, (posed[i] - (p0 + Eigen::Vector3f(-0.5f, 0, 0))).norm());
      }
    }
  }
  EXPECT_GT(bottom, 0);
  EXPECT_GT(top, 0);
  EXPECT_GT(top_moved, 0.5) << "the animation turns the top joint";
}

TEST(GltfSubjectTest, FoxLoadsEveryAnimationAndRejectsAnUnknownOne) {
  const auto fox = Assets() / "Fox/glTF/Fox.gltf";
  for (const char* a : {"Survey", "Walk", "Run", "2"}) {
    ASSERT_OK_AND_ASSIGN(auto s, GltfSubject::Load(fox, a));
    EXPECT_EQ(s->num_vertices(), 1728u);
    EXPECT_GT(s->duration_s(), 0.3);
    std::vector<Eigen::Vector3f> v;
    s->PositionsAt(0, &v);
    const auto [lo, hi] = Bounds(v);
    EXPECT_NEAR((hi - lo).maxCoeff(), 1.75f, 0.01f);
    EXPECT_NEAR(lo.y(), 0.0f, 0.01f);
  }
  auto bad = GltfSubject::Load(fox, "Dance");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("Survey"), std::string::npos) << bad.status().ToString();
  EXPECT_NE(bad.status().message().find("Fox.gltf"), std::string::npos);
}

TEST(SubjectSpecTest, BadSpecsGiveClearErrors) {
  auto a = MakeSubject("teapot", testing::SourceDir());
  ASSERT_FALSE(a.ok());
  EXPECT_NE(a.status().message().find("gltf:PATH"), std::string::npos);
  auto b = MakeSubject("mesh:" + (Assets() / "scans/bun_zipper.ply").string() + ":wobble", testing::SourceDir());
  ASSERT_FALSE(b.ok());
  EXPECT_NE(b.status().message().find("bend"), std::string::npos);
  auto c = MakeSubject("gltf:/nonexistent/x.glb", testing::SourceDir());
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), StatusCode::kNotFound);
}

TEST(Md2SubjectTest, SydneyLoadsWithFixedTopologyAndMoves) {
  ASSERT_OK_AND_ASSIGN(auto s, MakeSubject("md2:" + (Assets() / "md2_sydney/sydney.md2").string(), {}));
  auto* md2 = dynamic_cast<Md2Subject*>(s.get());
  ASSERT_NE(md2, nullptr);
  EXPECT_EQ(md2->num_keyframes(), 198);
  EXPECT_EQ(s->triangles().size(), 679u);
  EXPECT_GE(s->num_vertices(), 342u);  // seams duplicate corners
  EXPECT_FALSE(s->texture().empty());
  std::vector<Eigen::Vector3f> v0, v1;
  s->PositionsAt(0, &v0);
  const auto [lo, hi] = Bounds(v0);
  EXPECT_NEAR(hi.y() - lo.y(), 1.75f, 0.05f) << "a standing human: height is the largest side";
  s->PositionsAt(3.0, &v1);
  ASSERT_EQ(v0.size(), v1.size());
  double moved = 0;
  for (size_t i = 0; i < v0.size(); ++i) moved = std::max<double>(moved, (v1[i] - v0[i]).norm());
  EXPECT_GT(moved, 0.05);
}

TEST(Md2SubjectTest, TruncatedFileIsRejectedNamingTheField) {
  testing::ScratchDir dir;
  const std::string bytes = testing::ReadFile(Assets() / "md2_sydney/sydney.md2");
  testing::WriteFile(dir / "cut.md2", bytes.substr(0, bytes.size() / 2));
  auto r = Md2Subject::Load(dir / "cut.md2");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("cut.md2"), std::string::npos);
  EXPECT_NE(r.status().message().find("frames"), std::string::npos) << r.status().ToString();
}

class MotionTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto m = ReadObj((Assets() / "scans/armadillo.obj").string());
    ASSERT_TRUE(m.ok()) << m.status().ToString();
    mesh_ = new TriangleMesh(std::move(m).value());
  }
  static void TearDownTestSuite() { delete mesh_; }
  static TriangleMesh* mesh_;
};
TriangleMesh* MotionTest::mesh_ = nullptr;

TEST_F(MotionTest, ObjReaderKeepsEveryVertexAndFace) {
  EXPECT_EQ(mesh_->vertices.size(), 49990u);
  EXPECT_EQ(mesh_->triangles.size(), 99976u);
}

TEST_F(MotionTest, FastMotionReachesOnePointFiveMetresPerSecond) {
  ASSERT_OK_AND_ASSIGN(auto s, MeshSubject::FromMesh(*mesh_, ProceduralMotion::kFast, "armadillo"));
  // Measured from the ground-truth meshes at 30 fps.
  const double speed = MaxSpeed(*s, 30.0, s->duration_s());
  EXPECT_GE(speed, 1.5);
  EXPECT_LT(speed, 10.0);
}

TEST_F(MotionTest, ContactPartsTouchThenSeparate) {
  ASSERT_OK_AND_ASSIGN(auto s, MeshSubject::FromMesh(*mesh_, ProceduralMotion::kContact, "armadillo"));
  ASSERT_EQ(s->num_vertices(), 2 * s->part_size());
  auto gap = [&](double t) {  // smallest x distance from part A's rightmost to part B's leftmost
    std::vector<Eigen::Vector3f> v;
    s->PositionsAt(t, &v);
    float a = -1e9f, b = 1e9f;
    for (size_t i = 0; i < v.size(); ++i) {
      if (i < s->part_size()) a = std::max(a, v[i].x());
      else b = std::min(b, v[i].x());
    }
    // The mirrored copy's extreme vertex is the mirror image of A's (same y and z), so a gap of
    // zero or less means the two surfaces meet.
    return b - a;
  };
  EXPECT_GT(gap(0.0), 0.3);
  EXPECT_LE(gap(1.0), 0.0) << "the parts touch (slightly overlap) at t = 1 s";
  EXPECT_GT(gap(2.0 - 1e-3), 0.3) << "and separate again";
}

TEST_F(MotionTest, SpinTurnsTheWholeBodyAndDeformationsKeepTheFloor) {
  ASSERT_OK_AND_ASSIGN(auto spin, MeshSubject::FromMesh(*mesh_, ProceduralMotion::kSpin, "armadillo"));
  std::vector<Eigen::Vector3f> a, b;
  spin->PositionsAt(0, &a);
  spin->PositionsAt(spin->duration_s() / 2, &b);
  // Half a turn about +y: (x, y, z) -> (-x, y, -z).
  for (size_t i = 0; i < a.size(); i += 97) EXPECT_LT((b[i] - Eigen::Vector3f(-a[i].x(), a[i].y(), -a[i].z())).norm(), 1e-4);
  for (ProceduralMotion m : {ProceduralMotion::kBend, ProceduralMotion::kTwist, ProceduralMotion::kBulge}) {
    ASSERT_OK_AND_ASSIGN(auto s, MeshSubject::FromMesh(*mesh_, m, "armadillo"));
    s->PositionsAt(0.5, &b);
    const auto [lo, hi] = Bounds(b);
    EXPECT_NEAR(lo.y(), 0.0f, 0.02f) << ProceduralMotionName(m);
    double moved = 0;
    spin->PositionsAt(0, &a);
    for (size_t i = 0; i < a.size(); ++i) moved = std::max<double>(moved, (b[i] - a[i]).norm());
    EXPECT_GT(moved, 0.05) << ProceduralMotionName(m) << " does not deform";
  }
}

TEST(MeshSubjectTest, BunnyPlyLoadsThroughTheSpec) {
  ASSERT_OK_AND_ASSIGN(auto s, MakeSubject("mesh:" + (Assets() / "scans/bun_zipper.ply").string() + ":twist", {}));
  EXPECT_EQ(s->num_vertices(), 35947u);
  EXPECT_EQ(s->triangles().size(), 69451u);
}

TEST(MeshSubjectTest, ObjErrorsNameTheLine) {
  testing::ScratchDir dir;
  testing::WriteFile(dir / "bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n");
  auto r = ReadObj((dir / "bad.obj").string());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("bad.obj:4"), std::string::npos) << r.status().ToString();
}

}  // namespace
}  // namespace holocap::capture
