// Test helpers: status assertions, paths to the source tree, build tree and shared data, and
// scratch directories.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "core/status.h"

#define HOLOCAP_TEST_CONCAT_INNER(a, b) a##b
#define HOLOCAP_TEST_CONCAT(a, b) HOLOCAP_TEST_CONCAT_INNER(a, b)

#define EXPECT_OK(expr)                                  \
  do {                                                   \
    const ::holocap::Status holocap_s_ = (expr);         \
    EXPECT_TRUE(holocap_s_.ok()) << holocap_s_.ToString(); \
  } while (0)
#define ASSERT_OK(expr)                                  \
  do {                                                   \
    const ::holocap::Status holocap_s_ = (expr);         \
    ASSERT_TRUE(holocap_s_.ok()) << holocap_s_.ToString(); \
  } while (0)
#define ASSERT_OK_AND_ASSIGN(lhs, rexpr) \
  ASSERT_OK_AND_ASSIGN_IMPL(HOLOCAP_TEST_CONCAT(holocap_r_, __LINE__), lhs, rexpr)
#define ASSERT_OK_AND_ASSIGN_IMPL(r, lhs, rexpr)              \
  auto r = (rexpr);                                           \
  ASSERT_TRUE(r.ok()) << r.status().ToString();               \
  lhs = std::move(r).value()

namespace holocap::testing {

// The source tree ($HOLOCAP_SOURCE_DIR, set by ctest).
std::filesystem::path SourceDir();
// The build tree ($HOLOCAP_BINARY_DIR).
std::filesystem::path BinaryDir();
// ../shared/data beside the source tree, or $HOLOCAP_SHARED_DATA.
std::filesystem::path SharedDataDir();
// A fresh, empty directory under the system temp dir, removed by the returned object.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& tag = "holocap-test");
  ~ScratchDir();
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

// Writes `text` to `path`, creating parent directories.
void WriteFile(const std::filesystem::path& path, const std::string& text);
std::string ReadFile(const std::filesystem::path& path);

// One run of the holocap CLI: its exit code (-1 when a signal ended it) and what it printed.
struct CommandRun {
  int exit_code = -1;
  std::string out;
  std::string err;
};

// Runs BinaryDir()/bin/holocap with `args` through the shell, stdout and stderr captured.
// `prefix` goes before the binary: environment assignments ("HOLOCAP_TOKEN=x"), `timeout 30`.
CommandRun RunHolocap(const std::string& args, const std::string& prefix = "");

}  // namespace holocap::testing
