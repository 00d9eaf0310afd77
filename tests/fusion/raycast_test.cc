// Raycast (fusion/kernels/raycast.cl) against the plain C++ reference in
// tests/reference/raycast_reference.h and against exact ray-sphere intersections of analytic SDFs
// uploaded with TsdfVolume::Upload.
#include "capture/simulator/studio8_rig.h"
#include "fusion/raycast.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "reference/analytic_tsdf.h"
#include "reference/raycast_reference.h"
#include "support/test_env.h"

namespace holocap::fusion {
namespace {

// Float kernel vs float reference: the same operations, but OpenCL's sqrt/divide are not
// correctly rounded, so a sample can land on the other side of a brick face or a zero crossing.
constexpr double kVertexTolerance_m = 1e-4;
constexpr double kNormalTolerance = 1e-3;
constexpr double kIntensityTolerance = 1e-3;
// Grazing rays whose hit/miss decision is a tie under float rounding.
constexpr double kMaxHitMismatchFraction = 2e-3;

cl::CameraParams MakeCamera(int w, int h, float f) {
  cl::CameraParams c{};
  c.fx = c.fy = f;
  c.cx = (w - 1) * 0.5f;
  c.cy = (h - 1) * 0.5f;
  c.width = w;
  c.height = h;
  c.unit_m = 0.001f;
  c.max_depth_m = 10.0f;
  return c;
}

// capture::LookAt (world y up) rolled 180° about the optical axis: image y follows world y.
Transform LookAtRolled(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  Transform t = capture::LookAt(eye, target);
  t.linear() = t.linear() * Eigen::Vector3d(-1, -1, 1).asDiagonal();
  return t;
}

struct Maps {
  std::vector<cl::Float4> vertex, normal;
  std::vector<cl_uint> color;
  std::vector<float> intensity;
};

class RaycastTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  const cl::Context& ctx() const { return registry_->context(); }
  void Download(const RaycastMaps& m, Maps* out) {
    ASSERT_OK_AND_ASSIGN(out->vertex, m.vertex.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(out->normal, m.normal.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(out->color, m.color.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(out->intensity, m.intensity.Download(ctx()));
  }
  std::unique_ptr<cl::ProgramRegistry> registry_;
};

// Two textured spheres on a floor plane, 1 cm voxels.
struct SpheresScene {
  Eigen::Vector3d c1{0.0, 0.0, 0.0}, c2{0.35, 0.1, 0.25};
  double r1 = 0.25, r2 = 0.15;
  double floor_y = 0.25;  // floor plane y = floor_y (y down), free space above it (y < floor_y)
  double Sdf(const Eigen::Vector3d& p) const {
    return std::min({reference::SphereSdf(p, c1, r1), reference::SphereSdf(p, c2, r2), floor_y - p.y()});
  }
  static Eigen::Vector3d Color(const Eigen::Vector3d& p) {
    return {128 + 100 * std::sin(25 * p.x()), 128 + 100 * std::cos(20 * p.y() + 3 * p.z()),
            128 + 90 * std::sin(15 * p.z())};
  }
};

TEST_F(RaycastTest, MatchesReferenceOnTexturedSpheresAndFloor) {
  const SpheresScene scene;
  TsdfVolumeOptions vo{.voxel_m = 0.01f, .truncation_m = 0.05f, .max_bricks = 8192};
  const HostBricks bricks = reference::SampleSdf([&](const Eigen::Vector3d& p) { return scene.Sdf(p); },
                                                 SpheresScene::Color, {-0.8, -0.6, -0.8}, {0.8, 0.6, 0.8},
                                                 vo.voxel_m, vo.truncation_m);
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, vo));
  ASSERT_OK(volume.Upload(bricks));
  const reference::HostTsdf host(bricks, vo.voxel_m, vo.truncation_m);
  const cl::CameraParams cam = MakeCamera(160, 120, 140.0f);
  int total_hits = 0;
  for (const Transform& pose : {LookAtRolled({0.3, -0.5, -1.4}, {0.1, 0.05, 0.1}),
                                LookAtRolled({-1.1, -0.3, 0.6}, {0.0, 0.1, 0.0})}) {
    RaycastOptions options;
    RaycastMaps maps;
    ASSERT_OK(Raycast(*registry_, volume, cam, pose, options, &maps));
    Maps d;
    Download(maps, &d);
    const float max_step = std::max(vo.voxel_m, options.max_step_fraction * vo.truncation_m);
    const auto ref = reference::Raycast(host, {cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height}, pose,
                                        options.min_depth_m, options.max_depth_m, max_step);
    int mismatches = 0, hits = 0;
    for (size_t i = 0; i < ref.size(); ++i) {
      const bool dev_hit = d.vertex[i].w == 1.0f;
      if (dev_hit != ref[i].hit) {
        ++mismatches;
        continue;
      }
      if (!dev_hit) {
        EXPECT_EQ(d.normal[i].w, 0.0f);
        EXPECT_EQ(d.intensity[i], 0.0f);
        continue;
      }
      ++hits;
      const Eigen::Vector3f v(d.vertex[i].x, d.vertex[i].y, d.vertex[i].z);
      const Eigen::Vector3f n(d.normal[i].x, d.normal[i].y, d.normal[i].z);
      ASSERT_LT((v - ref[i].vertex).norm(), kVertexTolerance_m) << "pixel " << i;
      ASSERT_LT((n - ref[i].normal).norm(), kNormalTolerance) << "pixel " << i;
      ASSERT_NEAR(d.intensity[i], ref[i].intensity, kIntensityTolerance) << "pixel " << i;
      EXPECT_GT(d.intensity[i], 0.0f);
      EXPECT_LT(n.dot(v.normalized()), 0.1f) << "normals face the camera (up to grazing rays)";
    }
    EXPECT_LE(mismatches, kMaxHitMismatchFraction * ref.size());
    EXPECT_GT(hits, static_cast<int>(ref.size() / 4));
    total_hits += hits;
  }
  EXPECT_GT(total_hits, 0);
}

TEST_F(RaycastTest, SphereDepthMatchesAnalyticIntersectionAtFiveMillimetreVoxels) {
  const Eigen::Vector3d centre(0.05, -0.03, 0.0);
  const double radius = 0.2;
  TsdfVolumeOptions vo{.voxel_m = 0.005f, .truncation_m = 0.025f, .max_bricks = 8192};
  const HostBricks bricks = reference::SampleSdf(
      [&](const Eigen::Vector3d& p) { return reference::SphereSdf(p, centre, radius); },
      [](const Eigen::Vector3d&) { return Eigen::Vector3d(200, 100, 50); }, centre.array() - 0.3,
      centre.array() + 0.3, vo.voxel_m, vo.truncation_m);
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, vo));
  ASSERT_OK(volume.Upload(bricks));
  const cl::CameraParams cam = MakeCamera(200, 160, 250.0f);
  const Transform pose = LookAtRolled({0.1, -0.2, -0.9}, centre);
  RaycastMaps maps;
  ASSERT_OK(Raycast(*registry_, volume, cam, pose, {}, &maps));
  Maps d;
  Download(maps, &d);
  int hits = 0, analytic_hits = 0, disagreements = 0;
  double max_error = 0, worst_cos = 1, max_surface_error = 0;
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const size_t i = static_cast<size_t>(y) * cam.width + x;
      const Eigen::Vector3d dc((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0);
      const Eigen::Vector3d dn = dc.normalized();
      const double t = reference::IntersectSphere(pose.translation(), pose.linear() * dn, centre, radius);
      const bool analytic = std::isfinite(t);
      const bool dev = d.vertex[i].w == 1.0f;
      analytic_hits += analytic;
      if (analytic != dev) {
        ++disagreements;  // only on the silhouette, checked below
        const Eigen::Vector3d closest = pose.translation() + pose.linear() * dn * (centre - pose.translation()).dot(pose.linear() * dn);
        EXPECT_LT(std::abs((closest - centre).norm() - radius), 2 * vo.voxel_m) << "pixel " << x << "," << y;
        continue;
      }
      if (!dev) continue;
      ++hits;
      const double z_true = t * dn.z();
      // Depth along a ray is ill-conditioned at grazing incidence (a surface error ε moves the hit
      // by ε/cos along the ray), so depth is checked where cos(incidence) ≥ 0.1 and, for every hit,
      // the distance of the hit point from the sphere.
      const double cos_incidence = std::abs((pose * (t * dn) - centre).normalized().dot(pose.linear() * dn));
      const Eigen::Vector3d hit_world = pose * Eigen::Vector3d(d.vertex[i].x, d.vertex[i].y, d.vertex[i].z);
      max_surface_error = std::max(max_surface_error, std::abs((hit_world - centre).norm() - radius));
      const double err = std::abs(d.vertex[i].z - z_true);
      if (cos_incidence >= 0.1 && err > max_error) {
        max_error = err;
        worst_cos = cos_incidence;
      }
      // The normal is the sphere's radial direction, in the camera frame.
      const Eigen::Vector3d p_world = pose * (t * dn);
      const Eigen::Vector3d n_true = pose.linear().transpose() * (p_world - centre).normalized();
      EXPECT_LT((Eigen::Vector3d(d.normal[i].x, d.normal[i].y, d.normal[i].z) - n_true).norm(), 0.02);
    }
  EXPECT_LT(max_error, 0.0005) << "depth error vs the analytic ray-sphere intersection";
  EXPECT_LT(max_surface_error, 0.0005) << "distance of a hit from the sphere";
  EXPECT_GT(hits, analytic_hits * 0.97);
  EXPECT_LT(disagreements, analytic_hits * 0.03);
  RecordProperty("max_depth_error_m", std::to_string(max_error));
  std::printf("sphere: %d hits, max |z - z_true| = %.3g m (at incidence cos %.3f), max distance from the sphere %.3g m\n",
              hits, max_error, worst_cos, max_surface_error);
}

TEST_F(RaycastTest, SkipsEmptySpaceToAFarSurfaceAndMissesAnEmptyVolume) {
  TsdfVolumeOptions vo{.voxel_m = 0.01f, .truncation_m = 0.04f, .max_bricks = 4096};
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, vo));
  const cl::CameraParams cam = MakeCamera(64, 48, 60.0f);
  RaycastMaps maps;
  ASSERT_OK(Raycast(*registry_, volume, cam, Transform::Identity(), {}, &maps));
  Maps d;
  Download(maps, &d);
  for (const cl::Float4& v : d.vertex) ASSERT_EQ(v.w, 0.0f);
  // A sphere 6 m away: ~150 unallocated bricks per ray before the band.
  const Eigen::Vector3d centre(0.0, 0.0, 6.0);
  ASSERT_OK(volume.Upload(reference::SampleSdf(
      [&](const Eigen::Vector3d& p) { return reference::SphereSdf(p, centre, 0.4); },
      [](const Eigen::Vector3d&) { return Eigen::Vector3d(50, 60, 70); }, centre.array() - 0.5, centre.array() + 0.5,
      vo.voxel_m, vo.truncation_m)));
  ASSERT_OK(Raycast(*registry_, volume, cam, Transform::Identity(), {}, &maps));
  Download(maps, &d);
  const size_t centre_pixel = 24 * 64 + 32;
  ASSERT_EQ(d.vertex[centre_pixel].w, 1.0f);
  const Eigen::Vector3d dn = Eigen::Vector3d((32 - cam.cx) / cam.fx, (24 - cam.cy) / cam.fy, 1.0).normalized();
  EXPECT_NEAR(d.vertex[centre_pixel].z, reference::IntersectSphere({0, 0, 0}, dn, centre, 0.4) * dn.z(), 0.001);
  // Beyond max_depth_m nothing is found.
  RaycastOptions near_only;
  near_only.max_depth_m = 5.0f;
  ASSERT_OK(Raycast(*registry_, volume, cam, Transform::Identity(), near_only, &maps));
  Download(maps, &d);
  for (const cl::Float4& v : d.vertex) ASSERT_EQ(v.w, 0.0f);
}

TEST_F(RaycastTest, PyramidAveragesBlocksWithHalvedIntrinsics) {
  const SpheresScene scene;
  TsdfVolumeOptions vo{.voxel_m = 0.01f, .truncation_m = 0.05f, .max_bricks = 8192};
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, vo));
  ASSERT_OK(volume.Upload(reference::SampleSdf([&](const Eigen::Vector3d& p) { return scene.Sdf(p); },
                                               SpheresScene::Color, {-0.8, -0.6, -0.8}, {0.8, 0.6, 0.8},
                                               vo.voxel_m, vo.truncation_m)));
  const cl::CameraParams cam = MakeCamera(161, 121, 140.0f);
  RaycastMaps fine;
  ASSERT_OK(Raycast(*registry_, volume, cam, LookAtRolled({0.3, -0.5, -1.4}, {0.1, 0.05, 0.1}), {}, &fine));
  std::array<RaycastMaps, kPyramidLevels> pyramid;
  RaycastPyramidOptions po;
  ASSERT_OK(BuildRaycastPyramid(*registry_, fine, po, &pyramid));
  for (int l = 1; l < kPyramidLevels; ++l) {
    const RaycastMaps& f = pyramid[l - 1];
    const RaycastMaps& c = pyramid[l];
    ASSERT_EQ(c.width, f.width / 2);
    ASSERT_EQ(c.height, f.height / 2);
    EXPECT_FLOAT_EQ(c.camera.fx, f.camera.fx * 0.5f);
    EXPECT_FLOAT_EQ(c.camera.cx, (f.camera.cx + 0.5f) * 0.5f - 0.5f);
    Maps fd, cd;
    Download(f, &fd);
    Download(c, &cd);
    int valid = 0;
    for (int v = 0; v < c.height; ++v)
      for (int u = 0; u < c.width; ++u) {
        double z_min = 1e9;
        for (int k = 0; k < 4; ++k) {
          const cl::Float4& p = fd.vertex[(2 * v + (k >> 1)) * f.width + 2 * u + (k & 1)];
          if (p.w > 0) z_min = std::min<double>(z_min, p.z);
        }
        Eigen::Vector3d sum = Eigen::Vector3d::Zero();
        int n = 0;
        for (int k = 0; k < 4; ++k) {
          const cl::Float4& p = fd.vertex[(2 * v + (k >> 1)) * f.width + 2 * u + (k & 1)];
          if (p.w > 0 && p.z - z_min <= po.max_delta_m) {
            sum += Eigen::Vector3d(p.x, p.y, p.z);
            ++n;
          }
        }
        const cl::Float4& got = cd.vertex[v * c.width + u];
        ASSERT_EQ(got.w > 0, n > 0);
        if (n == 0) continue;
        ++valid;
        EXPECT_LT((Eigen::Vector3d(got.x, got.y, got.z) - sum / n).norm(), 1e-5);
        const cl::Float4& nn = cd.normal[v * c.width + u];
        EXPECT_NEAR(std::sqrt(nn.x * nn.x + nn.y * nn.y + nn.z * nn.z), 1.0, 1e-5);
      }
    EXPECT_GT(valid, c.width * c.height / 4);
  }
}

TEST_F(RaycastTest, RejectsBadOptionsCameraAndPose) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 16}));
  RaycastMaps maps;
  RaycastOptions bad;
  bad.max_step_fraction = 2.0f;
  EXPECT_EQ(Raycast(*registry_, volume, MakeCamera(8, 8, 8), Transform::Identity(), bad, &maps).code(),
            StatusCode::kInvalidArgument);
  cl::CameraParams nan_cam = MakeCamera(8, 8, 8);
  nan_cam.fx = std::nanf("");
  EXPECT_EQ(Raycast(*registry_, volume, nan_cam, Transform::Identity(), {}, &maps).code(),
            StatusCode::kInvalidArgument);
  Transform scaled = Transform::Identity();
  scaled.linear() *= 2.0;
  EXPECT_EQ(Raycast(*registry_, volume, MakeCamera(8, 8, 8), scaled, {}, &maps).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::fusion
