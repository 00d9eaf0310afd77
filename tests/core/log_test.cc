#include "core/log.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <fstream>

#include "support/test_env.h"

namespace holocap {
namespace {

TEST(LogTest, JsonSinkWritesOneEscapedObjectPerLine) {
  testing::ScratchDir dir;
  const std::string path = (dir / "log.jsonl").string();
  ASSERT_OK(InitLogging({.level = "debug", .json_path = path, .quiet = true}));
  spdlog::info("frame {} from \"bar{}\"\tok", 12, 3);
  spdlog::debug("second line");
  spdlog::default_logger()->flush();
  std::ifstream in(path);
  std::string line;
  std::vector<nlohmann::json> lines;
  while (std::getline(in, line)) lines.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[0]["msg"], "frame 12 from \"bar3\"\tok");
  EXPECT_EQ(lines[0]["level"], "info");
  EXPECT_EQ(lines[1]["level"], "debug");
  EXPECT_GT(lines[0]["time"].get<double>(), 1.6e9);
  ASSERT_OK(InitLogging({}));
}

TEST(LogTest, UnknownLevelIsInvalidArgument) {
  const Status s = InitLogging({.level = "loud"});
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("loud"), std::string::npos);
}

TEST(LogTest, UnwritableJsonPathIsAnError) {
  EXPECT_FALSE(InitLogging({.json_path = "/nonexistent/dir/log.jsonl"}).ok());
}

}  // namespace
}  // namespace holocap
