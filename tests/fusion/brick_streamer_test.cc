// BrickStreamer: bricks leave the device pool for the host store and come back exactly; revisits
// merge with the same weighted average as integration; the triggers and the pool overflow path.
#include "fusion/brick_streamer.h"

#include <gtest/gtest.h>

#include <cmath>

#include <map>
#include <random>
#include <utility>

#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "support/test_env.h"

namespace holocap::fusion {
namespace {

struct Less {
  bool operator()(const Eigen::Vector3i& a, const Eigen::Vector3i& b) const {
    return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
  }
};
using BrickMap = std::map<Eigen::Vector3i, std::vector<Voxel>, Less>;

BrickMap ToMap(const HostBricks& h) {
  BrickMap m;
  for (size_t i = 0; i < h.coords.size(); ++i)
    m[h.coords[i]] = std::vector<Voxel>(h.voxels.begin() + i * kBrickVoxels, h.voxels.begin() + (i + 1) * kBrickVoxels);
  return m;
}

// A 1-brick-thick corridor of `n` bricks along +x (5 mm voxels: 4 cm bricks, so 100 bricks = 4 m),
// random voxel contents with weights in [1, 20].
HostBricks Corridor(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> t(-1, 1), w(1, 20);
  HostBricks h;
  for (int i = 0; i < n; ++i) {
    h.coords.push_back({i, 0, 0});
    for (int v = 0; v < kBrickVoxels; ++v)
      h.voxels.push_back({t(rng), w(rng), static_cast<uint32_t>(0xff000000u | (rng() & 0xffffffu))});
  }
  return h;
}

// Bricks [0, n/2) and [n/2, n) of `all` as two sets.
std::pair<HostBricks, HostBricks> Halves(const HostBricks& all) {
  const size_t n = all.coords.size();
  std::pair<HostBricks, HostBricks> out;
  for (size_t i = 0; i < n; ++i) {
    HostBricks& h = i < n / 2 ? out.first : out.second;
    h.coords.push_back(all.coords[i]);
    h.voxels.insert(h.voxels.end(), all.voxels.begin() + i * kBrickVoxels, all.voxels.begin() + (i + 1) * kBrickVoxels);
  }
  return out;
}

bool SameVoxels(const std::vector<Voxel>& a, const std::vector<Voxel>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (a[i].tsdf != b[i].tsdf || a[i].weight != b[i].weight || a[i].color != b[i].color) return false;
  return true;
}

class BrickStreamerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  std::unique_ptr<cl::ProgramRegistry> registry_;
};

TEST_F(BrickStreamerTest, FarBricksLeaveTheDeviceAndComeBackBitExact) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 256}));
  const HostBricks corridor = Corridor(200, 7);  // 8 m
  // 200 bricks do not fit 256 × 0.75: feed them in two halves, streaming in between.
  HostBricks first, second;
  for (int i = 0; i < 200; ++i) {
    HostBricks& h = i < 100 ? first : second;
    h.coords.push_back(corridor.coords[i]);
    h.voxels.insert(h.voxels.end(), corridor.voxels.begin() + i * kBrickVoxels,
                    corridor.voxels.begin() + (i + 1) * kBrickVoxels);
  }
  BrickStreamer streamer({.active_radius_m = 1.0f});
  ASSERT_OK(volume.Upload(first));
  BrickStreamReport r;
  ASSERT_OK(streamer.Pass({0, 0, 0}, &volume, &r));  // sensor at x = 0: bricks 0..24 stay (centres ≤ 1 m)
  EXPECT_TRUE(r.ran);
  EXPECT_EQ(r.device_bricks, 25);
  EXPECT_EQ(r.streamed_out, 75);
  EXPECT_EQ(r.host_bricks, 75);
  ASSERT_OK_AND_ASSIGN(int used, volume.NumBricks());
  EXPECT_EQ(used, 25);
  ASSERT_OK(volume.Upload(second));
  ASSERT_OK(streamer.Pass({6.0, 0, 0}, &volume, &r));  // sensor at x = 6 m: bricks 125..174 on the device
  EXPECT_EQ(r.device_bricks, 50);
  EXPECT_EQ(r.host_bricks, 150);
  EXPECT_EQ(r.merged, 0);
  // Everything is still there, bit for bit.
  ASSERT_OK_AND_ASSIGN(HostBricks all, streamer.AllBricks(volume));
  const BrickMap expect = ToMap(corridor), got = ToMap(all);
  ASSERT_EQ(got.size(), expect.size());
  for (const auto& [c, v] : expect) {
    ASSERT_TRUE(got.count(c)) << c.transpose();
    EXPECT_TRUE(SameVoxels(got.at(c), v)) << "brick " << c.transpose() << " changed";
  }
  // Back to x = 0: the first bricks return to the device unchanged.
  ASSERT_OK(streamer.Pass({0, 0, 0}, &volume, &r));
  EXPECT_EQ(r.streamed_in, 25);
  ASSERT_OK_AND_ASSIGN(HostBricks device, volume.Download());
  const BrickMap on_device = ToMap(device);
  ASSERT_EQ(on_device.size(), 25u);
  for (const auto& [c, v] : on_device) EXPECT_TRUE(SameVoxels(v, expect.at(c))) << c.transpose();
}

TEST_F(BrickStreamerTest, ARevisitedBrickMergesAsAWeightedAverage) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_weight = 30.0f, .max_bricks = 64}));
  const HostBricks old_copy = Corridor(1, 1), fresh = Corridor(1, 2);
  BrickStreamer streamer({.active_radius_m = 0.5f});
  ASSERT_OK(volume.Upload(old_copy));
  BrickStreamReport r;
  ASSERT_OK(streamer.Pass({5.0, 0, 0}, &volume, &r));  // the brick goes to the store
  EXPECT_EQ(r.host_bricks, 1);
  ASSERT_OK(volume.Upload(fresh));                    // the sensor came back: a fresh allocation
  ASSERT_OK(streamer.Pass({0, 0, 0}, &volume, &r));
  EXPECT_EQ(r.merged, 1);
  EXPECT_EQ(r.host_bricks, 0);
  ASSERT_OK_AND_ASSIGN(HostBricks device, volume.Download());
  ASSERT_EQ(device.coords.size(), 1u);
  for (int i = 0; i < kBrickVoxels; ++i) {
    const Voxel& a = fresh.voxels[i];
    const Voxel& b = old_copy.voxels[i];
    const double w = double(a.weight) + b.weight;
    EXPECT_NEAR(device.voxels[i].tsdf, (double(a.tsdf) * a.weight + double(b.tsdf) * b.weight) / w, 1e-5);
    EXPECT_FLOAT_EQ(device.voxels[i].weight, std::min<float>(static_cast<float>(w), 30.0f));
    for (int k = 0; k < 3; ++k) {
      const double ca = (a.color >> (8 * k)) & 255u, cb = (b.color >> (8 * k)) & 255u;
      EXPECT_NEAR(double((device.voxels[i].color >> (8 * k)) & 255u), (ca * a.weight + cb * b.weight) / w, 0.51);
    }
  }
}

TEST_F(BrickStreamerTest, TriggersHighWaterAndMotionOnly) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 100}));
  BrickStreamer streamer({.active_radius_m = 1.0f, .high_water = 0.5f, .reload_distance_m = 0.5f});
  ASSERT_OK(volume.Upload(Corridor(40, 3)));
  BrickStreamReport r;
  ASSERT_OK(streamer.Update({0, 0, 0}, &volume, &r));
  EXPECT_FALSE(r.ran) << "40 of 100 bricks is below the 50 % high-water mark and the store is empty";
  ASSERT_OK(volume.Upload(Corridor(60, 3)));  // 60 bricks: above high water
  ASSERT_OK(streamer.Update({0, 0, 0}, &volume, &r));
  EXPECT_TRUE(r.ran);
  EXPECT_EQ(r.device_bricks, 25);
  ASSERT_OK(streamer.Update({0.3, 0, 0}, &volume, &r));
  EXPECT_FALSE(r.ran) << "moved 0.3 m < reload distance";
  ASSERT_OK(streamer.Update({0.8, 0, 0}, &volume, &r));
  EXPECT_TRUE(r.ran) << "moved 0.8 m with bricks in the store";
  EXPECT_EQ(r.device_bricks, 45);  // bricks 0..44: centres (i + 0.5)·4 cm within 1 m of x = 0.8
}

TEST_F(BrickStreamerTest, ActiveSetLargerThanThePoolKeepsTheNearestAndLosesNothing) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 32}));
  const HostBricks corridor = Corridor(60, 5);
  const auto [first, second] = Halves(corridor);
  // One streamer whose radius (10 m) covers all 60 bricks seen from x = 0, but only 32 slots: above
  // high water (0.75 · 32 = 24), so the nearest 19 (low water, 0.6 · 32) stay on the device and
  // leave slots for new surface, the rest wait on the host.
  BrickStreamReport r;
  BrickStreamer one({.active_radius_m = 10.0f});
  ASSERT_OK(volume.Upload(first));
  ASSERT_OK(one.Pass({100.0, 0, 0}, &volume, &r));  // 100 m away: everything to the store
  EXPECT_EQ(r.host_bricks, 30);
  ASSERT_OK(volume.Upload(second));
  ASSERT_OK(one.Pass({0, 0, 0}, &volume, &r));
  EXPECT_EQ(r.not_fitted, 41);
  EXPECT_EQ(r.device_bricks, 19);
  EXPECT_EQ(r.host_bricks, 41);
  EXPECT_NEAR(r.kept_radius_m, Eigen::Vector3d(18.5, 0.5, 0.5).norm() * 0.04, 1e-6);  // brick 18's centre
  ASSERT_OK_AND_ASSIGN(HostBricks device, volume.Download());
  for (const Eigen::Vector3i& c : device.coords) EXPECT_LT(c.x(), 19) << "a far brick took a near one's slot";
  // Below high water now: the next frame does not start another pass.
  ASSERT_OK(one.Update({0, 0, 0}, &volume, &r));
  EXPECT_FALSE(r.ran);
  ASSERT_OK_AND_ASSIGN(HostBricks all, one.AllBricks(volume));
  const BrickMap expect = ToMap(corridor), got = ToMap(all);
  ASSERT_EQ(got.size(), expect.size());
  for (const auto& [c, v] : expect) EXPECT_TRUE(SameVoxels(got.at(c), v)) << "brick " << c.transpose() << " changed";
}

// A cut ranked by the view: the sensor stands at brick 30 of a 60-brick corridor and looks down it
// (+x); the 19 bricks kept are those nearest the point 2 m ahead, the far end of the corridor, not
// the ones around the sensor (behind it as much as in front).
TEST_F(BrickStreamerTest, ACutKeepsTheBricksNearestTheViewNotTheSensor) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 32}));
  BrickStreamer streamer({.active_radius_m = 10.0f});
  ASSERT_OK(streamer.Pass({100.0, 0, 0}, &volume, nullptr));  // nothing yet: a pass that stores nothing
  const HostBricks corridor = Corridor(60, 9);
  const auto [first, second] = Halves(corridor);
  ASSERT_OK(volume.Upload(first));
  ASSERT_OK(streamer.Pass({100.0, 0, 0}, &volume, nullptr));  // the first half to the store
  ASSERT_OK(volume.Upload(second));
  Eigen::Isometry3d world_T_sensor = Eigen::Isometry3d::Identity();
  world_T_sensor.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY()).toRotationMatrix();  // z → +x
  world_T_sensor.translation() = Eigen::Vector3d(30.5 * 0.04, 0.02, 0.02);
  BrickStreamReport r;
  ASSERT_OK(streamer.Update(world_T_sensor, &volume, &r));
  ASSERT_TRUE(r.ran);
  EXPECT_EQ(r.device_bricks, 19);
  EXPECT_EQ(r.not_fitted, 41);
  ASSERT_OK_AND_ASSIGN(HostBricks device, volume.Download());
  for (const Eigen::Vector3i& c : device.coords) EXPECT_GE(c.x(), 41) << "a brick away from the view was kept";
  ASSERT_OK_AND_ASSIGN(HostBricks all, streamer.AllBricks(volume));
  EXPECT_EQ(all.coords.size(), 60u);
}

TEST_F(BrickStreamerTest, RejectsBadOptions) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume volume, TsdfVolume::Create(*registry_, {.max_bricks = 16}));
  BrickStreamer bad({.active_radius_m = -1.0f});
  const Status s = bad.Update({0, 0, 0}, &volume, nullptr);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("streaming.active_radius_m"), std::string::npos) << s.message();
  for (float low : {0.0f, 1.5f, NAN}) {
    BrickStreamer bad_low({.low_water = low});
    const Status sl = bad_low.Update({0, 0, 0}, &volume, nullptr);
    EXPECT_EQ(sl.code(), StatusCode::kInvalidArgument);
    EXPECT_NE(sl.message().find("streaming.low_water"), std::string::npos) << sl.message();
  }
  BrickStreamer ok;
  EXPECT_EQ(ok.Update({0, 0, 0}, nullptr, nullptr).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::fusion
