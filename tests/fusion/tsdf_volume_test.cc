#include "fusion/tsdf_volume.h"

#include <gtest/gtest.h>

#include <random>

#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "support/test_env.h"

namespace holocap::fusion {
namespace {

class TsdfVolumeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  std::unique_ptr<cl::ProgramRegistry> registry_;
};

TEST_F(TsdfVolumeTest, NewVolumeIsEmpty) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume v, TsdfVolume::Create(*registry_, {.max_bricks = 64}));
  EXPECT_EQ(*v.NumBricks(), 0);
  EXPECT_EQ(*v.DroppedBricksTotal(), 0);
  EXPECT_EQ(v.params().hash_mask, 127);
  ASSERT_OK_AND_ASSIGN(HostBricks b, v.Download());
  EXPECT_TRUE(b.coords.empty());
}

TEST_F(TsdfVolumeTest, UploadDownloadRoundTripsExactly) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume v, TsdfVolume::Create(*registry_, {.max_bricks = 64}));
  HostBricks in;
  std::mt19937 prng(3);
  std::uniform_real_distribution<float> u(-1, 1);
  for (int i = 0; i < 20; ++i) {
    in.coords.push_back({i - 10, (i * 7) % 5 - 2, -i});
    for (int k = 0; k < kBrickVoxels; ++k) in.voxels.push_back({u(prng), std::abs(u(prng)) * 10, static_cast<uint32_t>(prng())});
  }
  ASSERT_OK(v.Upload(in));
  ASSERT_OK_AND_ASSIGN(HostBricks out, v.Download());
  ASSERT_EQ(out.coords, in.coords);
  ASSERT_EQ(out.voxels.size(), in.voxels.size());
  for (size_t i = 0; i < in.voxels.size(); ++i) {
    EXPECT_EQ(out.voxels[i].tsdf, in.voxels[i].tsdf);
    EXPECT_EQ(out.voxels[i].weight, in.voxels[i].weight);
    EXPECT_EQ(out.voxels[i].color, in.voxels[i].color);
  }
  // Uploading the same bricks again overwrites instead of allocating.
  ASSERT_OK(v.Upload(in));
  EXPECT_EQ(*v.NumBricks(), 20);
  ASSERT_OK(v.Reset());
  EXPECT_EQ(*v.NumBricks(), 0);
}

TEST_F(TsdfVolumeTest, FullPoolIsResourceExhaustedAndChangesNothing) {
  ASSERT_OK_AND_ASSIGN(TsdfVolume v, TsdfVolume::Create(*registry_, {.max_bricks = 4}));
  HostBricks in;
  for (int i = 0; i < 5; ++i) {
    in.coords.push_back({i, 0, 0});
    in.voxels.resize(in.voxels.size() + kBrickVoxels, Voxel{0.5f, 1.0f, 0u});
  }
  const Status s = v.Upload(in);
  EXPECT_EQ(s.code(), StatusCode::kResourceExhausted);
  EXPECT_EQ(*v.NumBricks(), 0);
}

TEST_F(TsdfVolumeTest, InvalidOptionsAreRejected) {
  EXPECT_EQ(TsdfVolume::Create(*registry_, {.voxel_m = 0}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(TsdfVolume::Create(*registry_, {.voxel_m = 0.01f, .truncation_m = 0.001f}).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(TsdfVolume::Create(*registry_, {.max_bricks = 0}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(TsdfVolume::Create(*registry_, {.max_bricks = 64, .hash_slots = 100}).status().code(),
            StatusCode::kInvalidArgument);
}

TEST(BrickKeyTest, MatchesDevicePackingAndIsInjective) {
  EXPECT_EQ(BrickKey({0, 0, 0}), (int64_t{1} << 62) | (int64_t{1} << 41) | (int64_t{1} << 20));
  EXPECT_NE(BrickKey({1, 0, 0}), BrickKey({0, 1, 0}));
  EXPECT_NE(BrickKey({-1, 0, 0}), BrickKey({0, 0, -1}));
  EXPECT_GT(BrickKey({-(1 << 20), -(1 << 20), -(1 << 20)}), -1) << "no key equals the empty sentinel";
}

}  // namespace
}  // namespace holocap::fusion
