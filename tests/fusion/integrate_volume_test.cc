// fusion/kernels/integrate_volume.cl against the double-precision host reference
// (tests/reference/tsdf_reference.h), plus the allocation, pool-full and zero-weight properties.
#include "capture/simulator/studio8_rig.h"
#include "fusion/integrate_volume.h"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "reference/tsdf_reference.h"
#include "support/test_env.h"

namespace holocap::fusion {
namespace {

using reference::RefView;

using capture::LookAt;  // camera at `eye` looking at `target` (x right, y down, z forward; world y up)

// A sphere in front of a tilted plane (cut at 1.2 m), with a per-pixel colour pattern.
RefView SphereOnPlane(const Eigen::Isometry3d& pose, int w, int h, double f) {
  RefView s = reference::RenderSphere(pose, f, f, (w - 1) / 2.0, (h - 1) / 2.0, w, h, {0.02, 0.01, 0.0}, 0.12, 0x3060c0);
  const RefView p = reference::RenderPlane(pose, f, f, (w - 1) / 2.0, (h - 1) / 2.0, w, h,
                                           Eigen::Vector3d(0.2, 0.1, 1.0).normalized(), -0.25, 0xa08020);
  for (size_t i = 0; i < s.depth.size(); ++i) {
    if (p.depth[i] > 0 && p.depth[i] < 1.2f && (s.depth[i] == 0 || p.depth[i] < s.depth[i])) {
      s.depth[i] = p.depth[i];
      s.normal[i] = p.normal[i];
      s.color[i] = p.color[i];
    }
    if (s.depth[i] > 0) s.color[i] ^= static_cast<uint32_t>((i * 37) % 64) * 0x010101u;  // texture
  }
  return s;
}

class IntegrateVolumeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  const cl::Context& ctx() const { return registry_->context(); }

  DeviceViews Upload(const std::vector<RefView>& views) {
    DeviceViews out;
    for (const RefView& v : views) {
      auto dv = reference::UploadView(ctx(), v);
      EXPECT_TRUE(dv.ok()) << dv.status().ToString();
      if (dv.ok()) out.views.push_back(std::move(dv).value());
    }
    return out;
  }

  // Compares every unambiguous voxel of every device brick with the reference. Returns the number
  // of observed voxels compared.
  static int CompareWithReference(const HostBricks& device, const reference::ReferenceTsdf& ref, int* ambiguous,
                                  int* examined = nullptr) {
    int compared = 0;
    int scratch = 0;
    examined = examined ? examined : &scratch;
    *ambiguous = 0;
    *examined = 0;
    for (size_t b = 0; b < device.coords.size(); ++b) {
      auto it = ref.bricks().find(device.coords[b]);
      EXPECT_TRUE(it != ref.bricks().end()) << "device brick " << device.coords[b].transpose() << " not in the reference";
      if (it == ref.bricks().end() || it->second.ambiguous) continue;
      for (int i = 0; i < kBrickVoxels; ++i) {
        const Voxel& d = device.voxels[b * kBrickVoxels + i];
        const reference::RefVoxel& r = it->second.voxels[i];
        if (r.ambiguous) {
          ++*ambiguous;
          continue;
        }
        ++*examined;
        const std::string where = fmt::format("brick ({}, {}, {}) voxel {}", device.coords[b].x(), device.coords[b].y(),
                                              device.coords[b].z(), i);
        if (std::abs(d.weight - r.weight) > 1e-4 * std::max(1.0, r.weight)) {
          ADD_FAILURE() << where << ": weight " << d.weight << " vs reference " << r.weight;
          return compared;
        }
        if (r.weight == 0) continue;
        if (std::abs(d.tsdf - r.tsdf) > 1e-4) {
          ADD_FAILURE() << where << ": tsdf " << d.tsdf << " vs reference " << r.tsdf;
          return compared;
        }
        if (((d.color >> 24) == 255u) != r.has_color) {
          ADD_FAILURE() << where << ": colour presence differs";
          return compared;
        }
        for (int k = 0; k < 3 && r.has_color; ++k)
          if (std::abs(static_cast<int>((d.color >> (8 * k)) & 255u) - r.rgb[k]) > 2) {
            ADD_FAILURE() << where << ": colour channel " << k << " " << ((d.color >> (8 * k)) & 255u) << " vs "
                          << r.rgb[k];
            return compared;
          }
        ++compared;
      }
    }
    return compared;
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;

  // Two frames of three views each, every voxel against the reference; `color_max_weight` as in
  // TsdfVolumeOptions (the reference applies the same cap to the colour's old weight), the brick
  // set walked from every `stride`-th pixel (IntegrateOptions::allocation_stride).
  void MatchesReferenceOverTwoFrames(float color_max_weight, int stride);
};

TEST_F(IntegrateVolumeTest, MatchesReferenceVoxelByVoxelOverTwoFrames) { MatchesReferenceOverTwoFrames(128.0f, 1); }

// The default allocation walks every second pixel's band: the same bricks as the reference's walk
// of those pixels, and the same voxels in them.
TEST_F(IntegrateVolumeTest, StridedAllocationMatchesReferenceVoxelByVoxel) {
  ASSERT_EQ(IntegrateOptions{}.allocation_stride, 2);
  MatchesReferenceOverTwoFrames(128.0f, 2);
}

// A colour cap below the observations' weights: the colour follows the last views.
TEST_F(IntegrateVolumeTest, CappedColourWeightMatchesReference) { MatchesReferenceOverTwoFrames(0.3f, 1); }

void IntegrateVolumeTest::MatchesReferenceOverTwoFrames(float color_max_weight, int stride) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume,
                       TsdfVolume::Create(*registry_, {.color_max_weight = color_max_weight, .max_bricks = 16384}));
  ASSERT_OK_AND_ASSIGN(VolumeIntegrator integrator, VolumeIntegrator::Create(*registry_, volume));
  reference::ReferenceTsdf ref({.color_max_weight = color_max_weight, .allocation_stride = stride});
  std::set<Eigen::Vector3i, reference::Vec3iLess> certain;
  std::mt19937 prng(7);
  std::uniform_real_distribution<double> jitter(-0.1, 0.1);
  for (int frame = 0; frame < 2; ++frame) {
    std::vector<RefView> views;
    for (int k = 0; k < 3; ++k) {
      const double a = 2.0 * M_PI * k / 3 + frame * 0.3;
      const Eigen::Vector3d eye(0.5 * std::sin(a) + jitter(prng), 0.15 + jitter(prng), 0.6 * std::cos(a) + 0.5);
      views.push_back(SphereOnPlane(LookAt(eye, {0, 0, 0}), 160, 120, 140.0));
    }
    IntegrateReport report;
    ASSERT_OK(integrator.Integrate(Upload(views), {.allocation_stride = stride}, &volume, &report));
    const auto c = ref.Integrate(views);
    certain.insert(c.begin(), c.end());
    EXPECT_EQ(report.views, 3);
    EXPECT_EQ(report.dropped_bricks, 0);
    EXPECT_GT(report.visible_bricks, 100);
  }
  ASSERT_OK_AND_ASSIGN(HostBricks device, volume.Download());
  // Allocated set: every brick certainly touched, nothing the reference could not have touched.
  std::set<Eigen::Vector3i, reference::Vec3iLess> device_set(device.coords.begin(), device.coords.end());
  EXPECT_EQ(device_set.size(), device.coords.size()) << "duplicate bricks";
  for (const auto& b : certain) EXPECT_TRUE(device_set.count(b)) << "missing brick " << b.transpose();
  int possible_only = 0;
  for (const auto& [b, brick] : ref.bricks()) possible_only += brick.ambiguous;
  EXPECT_LE(possible_only, static_cast<int>(ref.bricks().size() / 100));
  int ambiguous = 0, examined = 0;
  const int compared = CompareWithReference(device, ref, &ambiguous, &examined);
  EXPECT_GT(compared, 20000);
  EXPECT_LT(ambiguous, examined / 50) << "too many voxels on a rounding border to be a meaningful comparison";
}

TEST_F(IntegrateVolumeTest, PlaneAllocatesBricksInProportionToItsAreaAndOnlyOnce) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 16384}));
  ASSERT_OK_AND_ASSIGN(VolumeIntegrator integrator, VolumeIntegrator::Create(*registry_, volume));
  const int w = 640, h = 480;
  const double f = 525, z = 1.5;
  // A fronto-parallel plane at z = 1.5 m filling the image.
  const RefView plane = reference::RenderPlane(Eigen::Isometry3d::Identity(), f, f, 319.5, 239.5, w, h,
                                               Eigen::Vector3d::UnitZ(), z, 0x808080);
  const DeviceViews views = Upload({plane});
  IntegrateReport first;
  ASSERT_OK(integrator.Integrate(views, {}, &volume, &first));
  const double brick_m = 0.04, mu = 0.025;
  const double area_bricks = (w * z / f) * (h * z / f) / (brick_m * brick_m);
  const double lo = area_bricks * (2 * mu / brick_m + 1) * 0.9;   // every brick of the band, at least
  const double hi = area_bricks * (2 * mu / brick_m + 2) * 1.15;  // plus the ray slant and the border
  EXPECT_EQ(first.allocated_bricks, first.visible_bricks);
  EXPECT_GE(first.bricks_in_use, lo);
  EXPECT_LE(first.bricks_in_use, hi);
  // The bounding box of the band would need (1.83/0.04)·(1.37/0.04)·(1.5/0.04) ≈ 58 000 bricks.
  IntegrateReport second;
  ASSERT_OK(integrator.Integrate(views, {}, &volume, &second));
  EXPECT_EQ(second.allocated_bricks, 0);
  EXPECT_EQ(second.visible_bricks, first.visible_bricks);
  EXPECT_EQ(second.bricks_in_use, first.bricks_in_use);
  ASSERT_OK_AND_ASSIGN(int n, volume.NumBricks());
  EXPECT_EQ(n, first.bricks_in_use);
  // And the band lies where the plane is: every allocated brick is within μ of z = 1.5 m.
  ASSERT_OK_AND_ASSIGN(HostBricks bricks, volume.Download());
  for (const auto& b : bricks.coords) {
    EXPECT_LE(b.z() * brick_m, z + mu + 1e-6);
    EXPECT_GE((b.z() + 1) * brick_m, z - mu - 1e-6);
  }
}

TEST_F(IntegrateVolumeTest, FullPoolDropsLoudlyAndStillIntegratesAllocatedBricks) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 40, .hash_slots = 8192}));
  ASSERT_OK_AND_ASSIGN(VolumeIntegrator integrator, VolumeIntegrator::Create(*registry_, volume));
  const std::vector<RefView> views = {SphereOnPlane(LookAt({0.1, 0.1, 0.7}, {0, 0, 0}), 160, 120, 140.0)};
  IntegrateReport report;
  ASSERT_OK(integrator.Integrate(Upload(views), {}, &volume, &report));
  EXPECT_EQ(report.bricks_in_use, 40);
  EXPECT_EQ(report.allocated_bricks, 40);
  EXPECT_GT(report.dropped_bricks, 0);
  EXPECT_EQ(report.probe_failures, 0);
  EXPECT_EQ(report.dropped_bricks + 40, report.visible_bricks);
  EXPECT_EQ(report.dropped_total, report.dropped_bricks);
  ASSERT_OK_AND_ASSIGN(int64_t dropped, volume.DroppedBricksTotal());
  EXPECT_EQ(dropped, report.dropped_bricks);
  // The allocated bricks hold exactly what the reference computes for them.
  reference::ReferenceTsdf ref({});
  ref.Integrate(views);
  ASSERT_OK_AND_ASSIGN(HostBricks device, volume.Download());
  ASSERT_EQ(device.coords.size(), 40u);
  int ambiguous = 0;
  EXPECT_GT(CompareWithReference(device, ref, &ambiguous), 1000);
  // The next frame reports the same shortfall again (no new drops, nothing silent).
  IntegrateReport again;
  ASSERT_OK(integrator.Integrate(Upload(views), {}, &volume, &again));
  EXPECT_EQ(again.dropped_bricks, report.dropped_bricks);
  EXPECT_EQ(again.allocated_bricks, 0);
  EXPECT_EQ(again.dropped_total, report.dropped_total);
}

TEST_F(IntegrateVolumeTest, EmptyViewChangesNothing) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 4096}));
  ASSERT_OK_AND_ASSIGN(VolumeIntegrator integrator, VolumeIntegrator::Create(*registry_, volume));
  RefView view = SphereOnPlane(LookAt({0.1, 0.1, 0.7}, {0, 0, 0}), 160, 120, 140.0);
  ASSERT_OK(integrator.Integrate(Upload({view}), {}, &volume, nullptr));
  ASSERT_OK_AND_ASSIGN(HostBricks before, volume.Download());
  std::fill(view.depth.begin(), view.depth.end(), 0.0f);
  IntegrateReport report;
  ASSERT_OK(integrator.Integrate(Upload({view}), {}, &volume, &report));
  EXPECT_EQ(report.visible_bricks, 0);
  ASSERT_OK_AND_ASSIGN(HostBricks after, volume.Download());
  ASSERT_EQ(after.coords, before.coords);
  for (size_t i = 0; i < before.voxels.size(); ++i) {
    ASSERT_EQ(after.voxels[i].tsdf, before.voxels[i].tsdf);
    ASSERT_EQ(after.voxels[i].weight, before.voxels[i].weight);
    ASSERT_EQ(after.voxels[i].color, before.voxels[i].color);
  }
  // No views at all is fine too.
  ASSERT_OK(integrator.Integrate(DeviceViews{}, {}, &volume, &report));
  EXPECT_EQ(report.views, 0);
}

TEST_F(IntegrateVolumeTest, ZeroWeightObservationsChangeNoVoxel) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 4096}));
  ASSERT_OK_AND_ASSIGN(VolumeIntegrator integrator, VolumeIntegrator::Create(*registry_, volume));
  RefView view = SphereOnPlane(LookAt({0.1, 0.1, 0.7}, {0, 0, 0}), 160, 120, 140.0);
  ASSERT_OK(integrator.Integrate(Upload({view}), {}, &volume, nullptr));
  ASSERT_OK_AND_ASSIGN(HostBricks before, volume.Download());
  // Same depth, no valid normals (band weight 0) and free-space weight 0: every weight is 0.
  std::fill(view.normal.begin(), view.normal.end(), Eigen::Vector3f::Zero());
  IntegrateReport report;
  ASSERT_OK(integrator.Integrate(Upload({view}), {.free_space_weight = 0.0f}, &volume, &report));
  EXPECT_GT(report.visible_bricks, 0);
  ASSERT_OK_AND_ASSIGN(HostBricks after, volume.Download());
  ASSERT_EQ(after.coords, before.coords);
  for (size_t i = 0; i < before.voxels.size(); ++i) {
    ASSERT_EQ(after.voxels[i].tsdf, before.voxels[i].tsdf);
    ASSERT_EQ(after.voxels[i].weight, before.voxels[i].weight);
  }
}

TEST_F(IntegrateVolumeTest, InvalidOptionsAndViewsAreRejected) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 64}));
  const DeviceViews views = Upload({SphereOnPlane(LookAt({0.1, 0.1, 0.7}, {0, 0, 0}), 32, 24, 30.0)});
  EXPECT_EQ(IntegrateViews(*registry_, views, {.free_space_weight = -1}, &volume, nullptr).code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(IntegrateViews(*registry_, views, {.incidence_ref = 0}, &volume, nullptr).code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(IntegrateViews(*registry_, views, {.distance_ref_m = NAN}, &volume, nullptr).code(),
            StatusCode::kInvalidArgument);
  for (int stride : {0, 5}) {
    const Status st = IntegrateViews(*registry_, views, {.allocation_stride = stride}, &volume, nullptr);
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
    EXPECT_NE(st.message().find("allocation_stride"), std::string::npos) << st.ToString();
  }
  DeviceViews bad = Upload({SphereOnPlane(LookAt({0.1, 0.1, 0.7}, {0, 0, 0}), 32, 24, 30.0)});
  bad.views[0].levels[0].width = 64;  // buffers hold 32 × 24
  bad.views[0].levels[0].camera.width = 64;
  const Status s = IntegrateViews(*registry_, bad, {}, &volume, nullptr);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("view 0"), std::string::npos) << s.ToString();
  ASSERT_OK_AND_ASSIGN(TsdfVolume other, TsdfVolume::Create(*registry_, {.max_bricks = 4096}));
  ASSERT_OK_AND_ASSIGN(VolumeIntegrator integrator, VolumeIntegrator::Create(*registry_, volume));
  EXPECT_EQ(integrator.Integrate(views, {}, &other, nullptr).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::fusion
