// `holocap serve` as a user runs it: errors name the option and the file, the token comes from
// --token, HOLOCAP_TOKEN or a printed random one, --frames stops it cleanly.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>

#include "core/ply_io.h"
#include "server/gateway/stream_server.h"
#include "server/gateway_test_meshes.h"
#include "support/test_env.h"

namespace holocap::server {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

using ServeRun = holocap::testing::CommandRun;

// `timeout 30 holocap serve --port 0 ARGS` with `env` before it.
ServeRun Serve(const std::string& args, const std::string& env = "env -u HOLOCAP_TOKEN") {
  return holocap::testing::RunHolocap("serve --port 0 " + args, env + " timeout 30");
}

TEST(ServeCommandTest, SampleWithFramesLimitExitsZero) {
  const ServeRun r = Serve("--frames 3 --fps 200 --token abc");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("60 meshes at 200 fps in a loop"));
  EXPECT_THAT(r.out, HasSubstr("3 meshes published"));
  EXPECT_THAT(r.out, Not(HasSubstr("#token=")));  // a given token is never printed
}

TEST(ServeCommandTest, TokenFromEnvironmentOrPrintedRandomOne) {
  const ServeRun env = Serve("--frames 1 --fps 200", "HOLOCAP_TOKEN=from-env");
  ASSERT_EQ(env.exit_code, 0) << env.err;
  EXPECT_THAT(env.out, Not(HasSubstr("#token=")));
  const ServeRun random = Serve("--frames 1 --fps 200");
  ASSERT_EQ(random.exit_code, 0) << random.err;
  EXPECT_THAT(random.out, HasSubstr("/#token="));
}

TEST(ServeCommandTest, MeshErrorsNameTheOptionAndFile) {
  holocap::testing::ScratchDir dir("holocap-serve-meshes");
  const ServeRun missing = Serve("--frames 1 --token t --meshes " + (dir / "nope").string());
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_THAT(missing.err, HasSubstr("--meshes"));
  EXPECT_THAT(missing.err, HasSubstr("nope"));

  holocap::testing::WriteFile(dir / "manifest.json",
                              R"({"format":"holocap-meshes","version":1,"fps":30,"frames":[)"
                              R"({"frame":0,"file":"mesh/000000.ply"},{"frame":1,"file":"mesh/000001.ply"}]})");
  std::filesystem::create_directories(dir / "mesh");
  ASSERT_OK(WritePly(test_meshes::WavyGrid(6, 1), (dir / "mesh/000000.ply").string()));
  holocap::testing::WriteFile(dir / "mesh/000001.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 3\n");
  const ServeRun broken = Serve("--frames 1 --token t --meshes " + dir.path().string());
  EXPECT_EQ(broken.exit_code, 1);
  EXPECT_THAT(broken.err, HasSubstr("frame 1"));

  ASSERT_OK(WritePly(test_meshes::WavyGrid(7, 2), (dir / "mesh/000001.ply").string()));
  const ServeRun good = Serve("--frames 4 --fps 200 --token t --meshes " + (dir / "manifest.json").string());
  ASSERT_EQ(good.exit_code, 0) << good.err;
  EXPECT_THAT(good.out, HasSubstr("2 meshes at 200 fps;"));  // no --loop
  EXPECT_THAT(good.out, HasSubstr("2 meshes published"));  // stops after the last mesh
}

TEST(ServeCommandTest, PortInUseIsARuntimeErrorWithAHint) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<StreamServer> other, StreamServer::Start({.port = 0, .token = "x"}));
  holocap::testing::ScratchDir dir("holocap-serve-port");
  const std::string bin = (holocap::testing::BinaryDir() / "bin/holocap").string();
  const std::string cmd = "timeout 30 " + bin + " serve --frames 1 --token t --port " + std::to_string(other->port()) +
                          " 2>" + (dir / "err").string() + " >/dev/null";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 1);
  EXPECT_THAT(holocap::testing::ReadFile(dir / "err"), HasSubstr("port in use"));
}

}  // namespace
}  // namespace holocap::server
