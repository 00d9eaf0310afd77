// Runs the real `holocap sequence check` on a written and on a broken sequence.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include <cstdlib>

#include "support/test_env.h"
#include "test_sequences.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;


using testing::CommandRun;
using testing::RunHolocap;

TEST(SequenceCliTest, CheckExitsZeroOnValidAndOneNamingTheFileOnBroken) {
  testing::ScratchDir dir;
  ASSERT_OK(testing_support::WriteSmallSequence(dir / "seq"));
  const CommandRun ok = RunHolocap("sequence check " + (dir / "seq").string());
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_THAT(ok.out, HasSubstr("'small', 30 fps, 3 frames"));
  EXPECT_THAT(ok.out, HasSubstr("bar1"));
  EXPECT_THAT(ok.out, HasSubstr("1 dropped cells"));
  EXPECT_THAT(ok.out, HasSubstr("valid"));

  const CommandRun json = RunHolocap("sequence check --json --deep " + (dir / "seq").string());
  ASSERT_EQ(json.exit_code, 0) << json.err;
  const nlohmann::json j = nlohmann::json::parse(json.out);
  EXPECT_TRUE(j["valid"].get<bool>());
  EXPECT_EQ(j["frames"].get<int>(), 3);
  EXPECT_EQ(j["dropped_cells"].get<int>(), 1);
  EXPECT_EQ(j["sensors"].size(), 2u);

  const fs::path missing = dir / "seq" / "bar0" / "depth" / "000002.png";
  fs::remove(missing);
  const CommandRun broken = RunHolocap("sequence check " + (dir / "seq").string());
  EXPECT_EQ(broken.exit_code, 1);
  EXPECT_THAT(broken.out, HasSubstr("INVALID"));
  EXPECT_THAT(broken.err, HasSubstr(missing.string()));

  fs::remove_all(dir / "seq" / "bar1");
  const CommandRun no_folder = RunHolocap("sequence check " + (dir / "seq").string());
  EXPECT_EQ(no_folder.exit_code, 1);
  EXPECT_THAT(no_folder.err, HasSubstr((dir / "seq" / "bar1").string()));

  EXPECT_EQ(RunHolocap("sequence import --from kinect2 a --out b").exit_code, 2);
}

}  // namespace
}  // namespace holocap::capture
