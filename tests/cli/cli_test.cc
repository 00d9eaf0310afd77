// Runs the real `holocap` binary and checks exit codes and messages.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include <cstdlib>

#include "support/test_env.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;

struct CommandRun {
  int exit_code;
  std::string out;
  std::string err;
};

CommandRun Holocap(const std::string& args, const std::string& env = "") {
  testing::ScratchDir dir("holocap-cli");
  const std::string bin = (testing::BinaryDir() / "bin/holocap").string();
  const std::string cmd = env + " " + bin + " " + args + " >" + (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(cmd.c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, testing::ReadFile(dir / "out"), testing::ReadFile(dir / "err")};
}

TEST(CliTest, VersionAndHelpExitZero) {
  const CommandRun v = Holocap("--version");
  EXPECT_EQ(v.exit_code, 0);
  EXPECT_THAT(v.out, HasSubstr("holocap 0."));
  const CommandRun h = Holocap("--help");
  EXPECT_EQ(h.exit_code, 0);
  EXPECT_THAT(h.out, HasSubstr("devices"));
}

TEST(CliTest, UnknownSubcommandExitsTwoWithOneLineReason) {
  const CommandRun r = Holocap("reconstrct");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("reconstrct"));
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

TEST(CliTest, MissingSubcommandAndBadOptionExitTwo) {
  EXPECT_EQ(Holocap("").exit_code, 2);
  const CommandRun r = Holocap("devices --no-such-flag");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("--no-such-flag"));
  EXPECT_EQ(Holocap("--device -3 devices").exit_code, 2);
  EXPECT_EQ(Holocap("--log-level loud devices").exit_code, 2);
}

TEST(CliTest, DevicesListsPoclCpuDeviceAndMarksDefault) {
  const CommandRun r = Holocap("devices");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("Portable Computing Language"));
  EXPECT_THAT(r.out, HasSubstr("type CPU"));
  EXPECT_THAT(r.out, HasSubstr("* ["));
  EXPECT_THAT(r.out, HasSubstr("OpenCL C 1.2"));
}

TEST(CliTest, DevicesJsonIsParseableAndHasOneDefault) {
  const CommandRun r = Holocap("devices --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  ASSERT_TRUE(j.is_array());
  ASSERT_FALSE(j.empty());
  int defaults = 0;
  for (const auto& d : j) defaults += d["default"].get<bool>();
  EXPECT_EQ(defaults, 1);
  EXPECT_GT(j[0]["compute_units"].get<int>(), 0);
}

TEST(CliTest, DeviceSelectionByFlagAndEnvironment) {
  const CommandRun by_flag = Holocap("--device 0 devices --json");
  ASSERT_EQ(by_flag.exit_code, 0);
  EXPECT_TRUE(nlohmann::json::parse(by_flag.out)[0]["default"].get<bool>());
  const CommandRun missing = Holocap("--device 99 devices");
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_THAT(missing.err, HasSubstr("--device 99"));
  const CommandRun bad_env = Holocap("devices", "HOLOCAP_DEVICE=gpu");
  EXPECT_EQ(bad_env.exit_code, 1);
  EXPECT_THAT(bad_env.err, HasSubstr("HOLOCAP_DEVICE='gpu'"));
}

}  // namespace
}  // namespace holocap
