// Runs the real `holocap train correspondences` on two tiny simulated takes (CesiumMan to train on,
// Fox held out; the demo's small studio, 16 frames, sensor noise on), with the quick linear
// candidates only: the model file it writes, measured again with `--evaluate`, gives exactly the
// held-out table the training run printed for its chosen candidate (the file is the model that was
// measured); the pairwise-consistency filter keeps a subset of each ratio's pairs and raises their
// precision; bad option combinations are usage errors, a missing model file a runtime error that
// names it.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>

#include "support/test_env.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;
using nlohmann::json;
using testing::CommandRun;
using testing::RunHolocap;

class TrainCommandTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    scratch_ = new testing::ScratchDir("holocap-train");
    const std::string rig = (testing::SourceDir() / "configs/rig/studio8-small.yaml").string();
    const std::string fox = (testing::SharedDataDir() / "3d-assets/Fox/glTF/Fox.gltf").string();
    for (const auto& [name, subject] : {std::pair<std::string, std::string>{"cm", "cesiumman"}, {"fox", "gltf:" + fox}}) {
      const CommandRun r = RunHolocap("-q simulate --rig " + rig + " --subject " + subject + " --frames 16 --out " +
                                      (*scratch_ / name).string());
      ASSERT_EQ(r.exit_code, 0) << r.err;
    }
  }
  static void TearDownTestSuite() {
    delete scratch_;
    scratch_ = nullptr;
  }
  static std::string Dir(const char* name) { return (*scratch_ / name).string(); }
  static testing::ScratchDir* scratch_;
};

testing::ScratchDir* TrainCommandTest::scratch_ = nullptr;

TEST_F(TrainCommandTest, TheWrittenModelMeasuresAsTrainedAndTheFilterRaisesPrecision) {
  const std::string model = Dir("m.bin");
  CommandRun r = RunHolocap("-q train correspondences --model linear --train " + Dir("cm") + " --heldout " + Dir("fox") +
                            " --out " + model + " --frames-per-take 2 --samples-per-frame 500 --report " +
                            Dir("train.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_TRUE(std::filesystem::exists(model));
  const json train = json::parse(testing::ReadFile(Dir("train.json")));
  const std::string chosen = train["chosen"];
  json chosen_table;
  for (const json& c : train["candidates"])
    if (c["name"] == chosen) chosen_table = c["heldout"]["takes"][0]["table"];
  ASSERT_EQ(chosen_table.size(), 8u);

  r = RunHolocap("-q train correspondences --evaluate " + model + " --heldout " + Dir("fox") + " --report " +
                 Dir("eval.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_FALSE(std::filesystem::exists(Dir("eval.bin")));
  const json plain = json::parse(testing::ReadFile(Dir("eval.json")));
  ASSERT_EQ(plain["candidates"].size(), 1u);
  const json& table = plain["candidates"][0]["heldout"]["takes"][0]["table"];
  ASSERT_EQ(table.size(), chosen_table.size());
  for (size_t i = 0; i < table.size(); ++i) {
    EXPECT_EQ(table[i]["pairs_per_frame"], chosen_table[i]["pairs_per_frame"]) << "ratio " << table[i]["ratio"];
    EXPECT_EQ(table[i]["precision"], chosen_table[i]["precision"]) << "ratio " << table[i]["ratio"];
  }

  r = RunHolocap("-q train correspondences --evaluate " + model + " --heldout " + Dir("fox") +
                 " --consistency-radius 0.15 --consistency-tol 0.015 --consistency-rel 0.05 --report " +
                 Dir("filtered.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json filtered = json::parse(testing::ReadFile(Dir("filtered.json")));
  EXPECT_EQ(filtered["consistency"]["radius_m"].get<double>(), 0.15f);
  const json& ft = filtered["candidates"][0]["heldout"]["takes"][0]["table"];
  ASSERT_EQ(ft.size(), table.size());
  for (size_t i = 0; i < ft.size(); ++i) {
    const double ratio = table[i]["ratio"].get<double>();
    std::printf("  ratio < %.2f: %.1f pairs/frame at %.3f → %.1f at %.3f\n", ratio,
                table[i]["pairs_per_frame"].get<double>(), table[i]["precision"].get<double>(),
                ft[i]["pairs_per_frame"].get<double>(), ft[i]["precision"].get<double>());
    EXPECT_LE(ft[i]["pairs_per_frame"].get<double>(), table[i]["pairs_per_frame"].get<double>());
    if (ratio >= 0.8) {
      EXPECT_GT(ft[i]["pairs_per_frame"].get<double>(), 20.0);
      EXPECT_GT(ft[i]["precision"].get<double>(), table[i]["precision"].get<double>() + 0.1);
    }
  }
}

// The option checks come before any take is read, so these need no simulated takes (and stay
// cheap under AddressSanitizer, where the trained run above is `heavy`).
TEST(TrainCommandOptionsTest, BadCombinationsAreUsageErrorsAndAMissingModelIsNamed) {
  testing::ScratchDir dir("holocap-train-options");
  const std::string takes = " --heldout " + (dir / "fox").string();
  EXPECT_EQ(RunHolocap("train correspondences --evaluate x.bin --train " + (dir / "cm").string() + takes).exit_code, 2);
  EXPECT_EQ(RunHolocap("train correspondences --evaluate x.bin --out y.bin" + takes).exit_code, 2);
  const CommandRun neither = RunHolocap("train correspondences" + takes);
  EXPECT_EQ(neither.exit_code, 1);
  EXPECT_THAT(neither.err, HasSubstr("--evaluate"));
  const std::string missing_model = (dir / "missing.bin").string();
  const CommandRun missing = RunHolocap("train correspondences --evaluate " + missing_model + takes);
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_THAT(missing.err, HasSubstr("missing.bin"));
  const CommandRun bad = RunHolocap("train correspondences --evaluate " + missing_model + takes + " --consistency-support 0");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_THAT(bad.err, HasSubstr("consistency_support"));
}

}  // namespace
}  // namespace holocap
