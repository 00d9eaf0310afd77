#include "core/file_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "support/test_env.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;

// A write, then a read back byte for byte (NUL and newlines included); a missing file is
// kNotFound naming it.
TEST(FileIoTest, AtomicWriteReadsBackExactlyAndMissingFilesAreNamed) {
  testing::ScratchDir dir;
  const std::string path = (dir / "bytes.bin").string();
  const std::string bytes("a\nb\0c\r\n", 7);
  ASSERT_OK(WriteFileAtomically(path, bytes));
  ASSERT_OK_AND_ASSIGN(const std::string back, ReadFileToString(path));
  EXPECT_EQ(back, bytes);
  const Result<std::string> missing = ReadFileToString((dir / "missing.json").string());
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(missing.status().message(), HasSubstr("missing.json: cannot open"));
}

TEST(FileIoTest, LineOfOffsetCountsNewlinesBeforeItAndClampsToTheEnd) {
  const std::string text = "ab\ncd\n\nef";
  EXPECT_EQ(LineOfOffset(text, 0), 1);
  EXPECT_EQ(LineOfOffset(text, 2), 1);  // the first newline itself
  EXPECT_EQ(LineOfOffset(text, 3), 2);
  EXPECT_EQ(LineOfOffset(text, 7), 4);
  EXPECT_EQ(LineOfOffset(text, 1000), 4);
  EXPECT_EQ(LineOfOffset("", 5), 1);
}

}  // namespace
}  // namespace holocap
