// Runs the real `holocap capture` on replayed bars and `holocap sequence rebuild-index`.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <fstream>

#include "calib/rig_io.h"
#include "support/test_env.h"
#include "test_sequences.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

using testing::CommandRun;
using testing::RunHolocap;

// rig.yaml of the small rig with each sensor replaying `seq` (extra URI query `query`).
void WriteReplayRig(const fs::path& path, const fs::path& seq, const std::string& query) {
  const std::string yaml = calib::RigToYaml(testing_support::SmallRig());
  std::ofstream out(path);
  std::istringstream in(yaml);
  std::string line;
  while (std::getline(in, line)) {
    out << line << "\n";
    if (line.find("- id: ") != std::string::npos)
      out << "    source: {depth: \"replay:" << seq.string() << query << "\"}\n";
  }
}

TEST(CaptureCliTest, RecordsReplayedBarsIntoAValidSequenceAndPrintsPerBarCounters) {
  testing::ScratchDir dir;
  ASSERT_OK(testing_support::WriteSmallSequence(dir / "take", 12));
  WriteReplayRig(dir / "rig.yaml", dir / "take", "");
  const CommandRun run = RunHolocap(
      "capture --rig " + (dir / "rig.yaml").string() + " --record " + (dir / "rec").string() +
                             " --frames 10");
  ASSERT_EQ(run.exit_code, 0) << run.err;
  EXPECT_THAT(run.out, HasSubstr("capture: 10 frame sets"));
  EXPECT_THAT(run.out, HasSubstr("bar0"));
  EXPECT_THAT(run.out, HasSubstr("bar1"));
  EXPECT_THAT(run.out, HasSubstr("recorded 10 frame sets"));
  const CommandRun check = RunHolocap("sequence check --deep " + (dir / "rec").string());
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
  EXPECT_THAT(check.out, HasSubstr("10 frames"));
  // frames 1 of the take drops bar1 (test_sequences.h): the recording has that dropped cell too.
  EXPECT_THAT(check.out, HasSubstr("1 dropped cells"));
}

TEST(CaptureCliTest, BadRigAndRebuildIndex) {
  testing::ScratchDir dir;
  ASSERT_OK(testing_support::WriteSmallSequence(dir / "take", 4));
  WriteReplayRig(dir / "rig.yaml", dir / "take", "?speed=2");
  const CommandRun bad = RunHolocap("capture --rig " + (dir / "rig.yaml").string() + " --frames 3");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_THAT(bad.err, HasSubstr("unknown key 'speed'"));
  const CommandRun usage = RunHolocap("capture --rig " + (dir / "rig.yaml").string() + " --frames 3 --seconds 2");
  EXPECT_EQ(usage.exit_code, 2);

  // A crash left a partial row and a stray image: rebuild-index repairs it, check passes.
  { std::ofstream(dir / "take" / "frames.csv", std::ios::app) << "4,1133333332,11"; }
  fs::copy_file(dir / "take" / "bar0/depth/000000.png", dir / "take" / "bar0/depth/000004.png");
  EXPECT_EQ(RunHolocap("sequence check " + (dir / "take").string()).exit_code, 1);
  const CommandRun rebuilt = RunHolocap("sequence rebuild-index " + (dir / "take").string());
  ASSERT_EQ(rebuilt.exit_code, 0) << rebuilt.err;
  EXPECT_THAT(rebuilt.out, HasSubstr("4 rows kept"));
  EXPECT_THAT(rebuilt.out, HasSubstr("1 stray"));
  EXPECT_EQ(RunHolocap("sequence check --deep " + (dir / "take").string()).exit_code, 0);
}

}  // namespace
}  // namespace holocap::capture
