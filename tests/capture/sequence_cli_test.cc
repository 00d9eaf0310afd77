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


struct CliRun {
  int exit_code;
  std::string out;
  std::string err;
};

CliRun Holocap(const std::string& args) {
  testing::ScratchDir dir("holocap-seq-cli");
  // The test binary lives in <build>/tests; holocap in <build>/bin. (HOLOCAP_BINARY_DIR, when the
  // environment has it, names the same build.)
  const fs::path build = std::getenv("HOLOCAP_BINARY_DIR") != nullptr
                             ? testing::BinaryDir()
                             : fs::read_symlink("/proc/self/exe").parent_path().parent_path();
  const std::string bin = (build / "bin/holocap").string();
  const std::string cmd = bin + " " + args + " >" + (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(cmd.c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, testing::ReadFile(dir / "out"), testing::ReadFile(dir / "err")};
}

TEST(SequenceCliTest, CheckExitsZeroOnValidAndOneNamingTheFileOnBroken) {
  testing::ScratchDir dir;
  ASSERT_OK(testing_support::WriteSmallSequence(dir / "seq"));
  const CliRun ok = Holocap("sequence check " + (dir / "seq").string());
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_THAT(ok.out, HasSubstr("'small', 30 fps, 3 frames"));
  EXPECT_THAT(ok.out, HasSubstr("bar1"));
  EXPECT_THAT(ok.out, HasSubstr("1 dropped cells"));
  EXPECT_THAT(ok.out, HasSubstr("valid"));

  const CliRun json = Holocap("sequence check --json --deep " + (dir / "seq").string());
  ASSERT_EQ(json.exit_code, 0) << json.err;
  const nlohmann::json j = nlohmann::json::parse(json.out);
  EXPECT_TRUE(j["valid"].get<bool>());
  EXPECT_EQ(j["frames"].get<int>(), 3);
  EXPECT_EQ(j["dropped_cells"].get<int>(), 1);
  EXPECT_EQ(j["sensors"].size(), 2u);

  const fs::path missing = dir / "seq" / "bar0" / "depth" / "000002.png";
  fs::remove(missing);
  const CliRun broken = Holocap("sequence check " + (dir / "seq").string());
  EXPECT_EQ(broken.exit_code, 1);
  EXPECT_THAT(broken.out, HasSubstr("INVALID"));
  EXPECT_THAT(broken.err, HasSubstr(missing.string()));

  fs::remove_all(dir / "seq" / "bar1");
  const CliRun no_folder = Holocap("sequence check " + (dir / "seq").string());
  EXPECT_EQ(no_folder.exit_code, 1);
  EXPECT_THAT(no_folder.err, HasSubstr((dir / "seq" / "bar1").string()));

  EXPECT_EQ(Holocap("sequence import --from kinect2 a --out b").exit_code, 2);
}

}  // namespace
}  // namespace holocap::capture
