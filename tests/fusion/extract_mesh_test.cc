// fusion/kernels/marching_cubes.cl: exactness on an analytic sphere, agreement with the host
// reference (tests/reference/tsdf_reference.h), and the end-to-end accuracy of integration + meshing.
#include "fusion/extract_mesh.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <tuple>

#include "core/ply_io.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "fusion/integrate_volume.h"
#include "reference/analytic_tsdf.h"
#include "reference/tsdf_reference.h"
#include "support/test_env.h"

namespace holocap::fusion {
namespace {

const Eigen::Vector3d kCentre(0.013, -0.007, 0.021);  // off the voxel grid
constexpr double kRadius = 0.1;

HostBricks Sphere(double voxel_m = 0.005, double mu = 0.025) {
  return reference::SampleSdf([](const Eigen::Vector3d& p) { return reference::SphereSdf(p, kCentre, kRadius); },
                              [](const Eigen::Vector3d& p) { return Eigen::Vector3d(128 + 1000 * p.x(), 100, 50); },
                              kCentre.array() - 0.2, kCentre.array() + 0.2, voxel_m, mu);
}

// Undirected edge → number of triangles using it; directed edges must be unique (consistent winding).
void ExpectClosedOrientedManifold(const TriangleMesh& m) {
  std::map<std::pair<int, int>, int> undirected;
  std::set<std::pair<int, int>> directed;
  for (const Eigen::Vector3i& t : m.triangles)
    for (int k = 0; k < 3; ++k) {
      const int a = t[k], b = t[(k + 1) % 3];
      ASSERT_NE(a, b) << "degenerate triangle";
      EXPECT_TRUE(directed.insert({a, b}).second) << "edge " << a << "-" << b << " twice in one direction";
      ++undirected[{std::min(a, b), std::max(a, b)}];
    }
  int bad = 0;
  for (const auto& [e, n] : undirected) bad += n != 2;
  EXPECT_EQ(bad, 0) << "edges not shared by exactly 2 triangles";
  // Genus 0: V − E + F = 2.
  EXPECT_EQ(static_cast<int64_t>(m.vertices.size()) - static_cast<int64_t>(undirected.size()) +
                static_cast<int64_t>(m.triangles.size()),
            2);
}

class ExtractMeshTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  std::unique_ptr<cl::ProgramRegistry> registry_;
};

TEST_F(ExtractMeshTest, AnalyticSphereIsAccurateWatertightAndWelded) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 4096}));
  const HostBricks bricks = Sphere();
  ASSERT_GT(bricks.coords.size(), 100u);
  ASSERT_OK(volume.Upload(bricks));
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ExtractMesh(*registry_, volume));
  ASSERT_GT(mesh.triangles.size(), 5000u);
  ASSERT_EQ(mesh.normals.size(), mesh.vertices.size());
  ASSERT_EQ(mesh.colors.size(), mesh.vertices.size());
  double worst = 0;
  std::set<Eigen::Vector3i, reference::Vec3iLess> bricks_hit;
  std::set<std::tuple<float, float, float>> unique;
  std::vector<bool> used(mesh.vertices.size(), false);
  for (const auto& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) used.at(t[k]) = true;
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Eigen::Vector3d p = mesh.vertices[i].cast<double>();
    worst = std::max(worst, std::abs((p - kCentre).norm() - kRadius));
    EXPECT_GT(mesh.normals[i].cast<double>().dot((p - kCentre).normalized()), 0.95) << "normal of vertex " << i << ": " << mesh.normals[i].transpose();
    EXPECT_NEAR(mesh.colors[i].r, 128 + 1000 * p.x(), 1.5);
    EXPECT_EQ(mesh.colors[i].g, 100);
    EXPECT_TRUE(unique.insert({mesh.vertices[i].x(), mesh.vertices[i].y(), mesh.vertices[i].z()}).second)
        << "duplicate vertex " << i;
    EXPECT_TRUE(used[i]) << "unused vertex " << i;
    bricks_hit.insert((p / 0.04).array().floor().cast<int>().matrix());
  }
  EXPECT_LE(worst, 0.0005);
  EXPECT_GT(bricks_hit.size(), 50u) << "the surface should cross many bricks";
  ExpectClosedOrientedManifold(mesh);
  // Counter-clockwise from outside: each face normal agrees with the outward direction.
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(), b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    ASSERT_GT((b - a).cross(c - a).dot((a + b + c) / 3 - kCentre), 0.0);
  }
}

TEST_F(ExtractMeshTest, MatchesHostReferenceWithHolesAndBorders) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume,
                       TsdfVolume::Create(*registry_, {.voxel_m = 0.006f, .truncation_m = 0.03f, .max_bricks = 4096}));
  HostBricks bricks = Sphere(0.006, 0.03);
  // Unobserved voxels (weight 0) punch holes; a few whole bricks are missing.
  std::mt19937 prng(11);
  std::uniform_real_distribution<float> u(0, 1);
  for (Voxel& v : bricks.voxels)
    if (u(prng) < 0.01f) v.weight = 0;
  for (int i = 0; i < 5; ++i) {
    const size_t b = prng() % bricks.coords.size();
    bricks.coords.erase(bricks.coords.begin() + b);
    bricks.voxels.erase(bricks.voxels.begin() + b * kBrickVoxels, bricks.voxels.begin() + (b + 1) * kBrickVoxels);
  }
  ASSERT_OK(volume.Upload(bricks));
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ExtractMesh(*registry_, volume, {.normals = false, .colors = false}));
  const TriangleMesh ref = reference::ReferenceMarchingCubes(bricks, 0.006);
  ASSERT_GT(ref.triangles.size(), 1000u);
  ASSERT_EQ(mesh.triangles.size(), ref.triangles.size());
  ASSERT_EQ(mesh.vertices.size(), ref.vertices.size());
  // Map each device vertex to the reference vertex at the same place (grid of 0.1 mm cells).
  std::map<std::tuple<int64_t, int64_t, int64_t>, std::vector<int>> grid;
  auto cell = [](const Eigen::Vector3f& p) {
    return std::make_tuple(static_cast<int64_t>(std::floor(p.x() / 1e-4)), static_cast<int64_t>(std::floor(p.y() / 1e-4)),
                           static_cast<int64_t>(std::floor(p.z() / 1e-4)));
  };
  for (size_t i = 0; i < ref.vertices.size(); ++i) grid[cell(ref.vertices[i])].push_back(static_cast<int>(i));
  std::vector<int> to_ref(mesh.vertices.size(), -1);
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const auto [cx, cy, cz] = cell(mesh.vertices[i]);
    for (int64_t dz = -1; dz <= 1; ++dz)
      for (int64_t dy = -1; dy <= 1; ++dy)
        for (int64_t dx = -1; dx <= 1; ++dx) {
          auto it = grid.find({cx + dx, cy + dy, cz + dz});
          if (it == grid.end()) continue;
          for (int j : it->second)
            if ((ref.vertices[j] - mesh.vertices[i]).norm() <= 1e-5) to_ref[i] = j;
        }
    ASSERT_GE(to_ref[i], 0) << "device vertex " << i << " has no reference vertex within 1e-5 m";
  }
  // Same triangles, same winding (compared as rotations to the smallest index first).
  auto canon = [](int a, int b, int c) {
    if (a <= b && a <= c) return std::make_tuple(a, b, c);
    if (b <= a && b <= c) return std::make_tuple(b, c, a);
    return std::make_tuple(c, a, b);
  };
  std::multiset<std::tuple<int, int, int>> ref_tris, dev_tris;
  for (const auto& t : ref.triangles) ref_tris.insert(canon(t[0], t[1], t[2]));
  for (const auto& t : mesh.triangles) dev_tris.insert(canon(to_ref[t[0]], to_ref[t[1]], to_ref[t[2]]));
  EXPECT_TRUE(ref_tris == dev_tris);
}

TEST_F(ExtractMeshTest, SphereSeenByEightCamerasIsWithinOneMillimetre) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 8192}));
  DeviceViews views;
  const double r = 0.15;
  const Eigen::Vector3d c(0.011, 0.004, -0.013);
  for (int k = 0; k < 8; ++k) {
    const double a = 2 * M_PI * k / 8;
    const double el = (k % 2 ? 0.35 : -0.25);
    const Eigen::Vector3d eye = c + 0.75 * Eigen::Vector3d(std::sin(a) * std::cos(el), std::sin(el), std::cos(a) * std::cos(el));
    const Eigen::Vector3d f = (c - eye).normalized();
    const Eigen::Vector3d right = f.cross(Eigen::Vector3d::UnitY()).normalized();
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.linear() << right, f.cross(right), f;
    pose.translation() = eye;
    ASSERT_OK_AND_ASSIGN(DeviceView v, reference::UploadView(registry_->context(),
                                                             reference::RenderSphere(pose, 525, 525, 319.5, 239.5, 640,
                                                                                     480, c, r, 0x4080c0)));
    views.views.push_back(std::move(v));
  }
  IntegrateReport report;
  ASSERT_OK(IntegrateViews(*registry_, views, {}, &volume, &report));
  EXPECT_EQ(report.dropped_bricks, 0);
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ExtractMesh(*registry_, volume));
  ASSERT_GT(mesh.vertices.size(), 10000u);
  std::vector<double> err;
  for (const auto& p : mesh.vertices) err.push_back(std::abs((p.cast<double>() - c).norm() - r));
  std::sort(err.begin(), err.end());
  double mean = 0;
  for (double e : err) mean += e / err.size();
  const double p95 = err[err.size() * 95 / 100];
  RecordProperty("mean_error_mm", std::to_string(mean * 1e3));
  RecordProperty("p95_error_mm", std::to_string(p95 * 1e3));
  EXPECT_LE(mean, 0.001);
  EXPECT_LE(p95, 0.0025);
  for (const Rgb8& col : mesh.colors) {
    ASSERT_EQ(col.r, 0xc0);
    ASSERT_EQ(col.b, 0x40);
  }
  // The mesh is a binary PLY away.
  testing::ScratchDir dir;
  ASSERT_OK(WritePly(mesh, (dir / "mesh.ply").string()));
  ASSERT_OK_AND_ASSIGN(TriangleMesh back, ReadPly((dir / "mesh.ply").string()));
  EXPECT_EQ(back.vertices.size(), mesh.vertices.size());
  EXPECT_EQ(back.triangles, mesh.triangles);
}

// The same bricks in another pool-slot order (on the device, slots come from atomic_inc in
// whatever order the allocating work-items ran) give the same mesh, byte for byte: what makes a
// re-processed take reproduce its meshes and everything built on their vertex order.
TEST_F(ExtractMeshTest, OutputOrderDoesNotDependOnPoolSlotOrder) {
  const HostBricks bricks = Sphere();
  HostBricks shuffled;
  std::vector<size_t> order(bricks.coords.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), std::mt19937(7));
  for (const size_t i : order) {
    shuffled.coords.push_back(bricks.coords[i]);
    shuffled.voxels.insert(shuffled.voxels.end(), bricks.voxels.begin() + i * kBrickVoxels,
                           bricks.voxels.begin() + (i + 1) * kBrickVoxels);
  }
  ASSERT_OK_AND_ASSIGN(TsdfVolume a, TsdfVolume::Create(*registry_, {.max_bricks = 4096}));
  ASSERT_OK_AND_ASSIGN(TsdfVolume b, TsdfVolume::Create(*registry_, {.max_bricks = 4096}));
  ASSERT_OK(a.Upload(bricks));
  ASSERT_OK(b.Upload(shuffled));
  // The pools really differ in slot order (else this test could not fail).
  ASSERT_OK_AND_ASSIGN(HostBricks da, a.Download());
  ASSERT_OK_AND_ASSIGN(HostBricks db, b.Download());
  ASSERT_EQ(da.coords.size(), db.coords.size());
  ASSERT_NE(da.coords, db.coords);
  ASSERT_OK_AND_ASSIGN(TriangleMesh ma, ExtractMesh(*registry_, a));
  ASSERT_OK_AND_ASSIGN(TriangleMesh mb, ExtractMesh(*registry_, b));
  ASSERT_GT(ma.triangles.size(), 5000u);
  EXPECT_EQ(ma.vertices, mb.vertices);
  EXPECT_EQ(ma.normals, mb.normals);
  EXPECT_EQ(ma.triangles, mb.triangles);
  ASSERT_EQ(ma.colors.size(), mb.colors.size());
  for (size_t i = 0; i < ma.colors.size(); ++i)
    ASSERT_TRUE(ma.colors[i].r == mb.colors[i].r && ma.colors[i].g == mb.colors[i].g && ma.colors[i].b == mb.colors[i].b)
        << "colour of vertex " << i;
}

TEST_F(ExtractMeshTest, EmptyVolumeGivesEmptyMeshAndBadOptionsAreRejected) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 64}));
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ExtractMesh(*registry_, volume));
  EXPECT_TRUE(mesh.empty());
  EXPECT_TRUE(mesh.vertices.empty());
  EXPECT_EQ(ExtractMesh(*registry_, volume, {.min_weight = -1}).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::fusion
