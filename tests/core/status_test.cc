#include "core/status.h"

#include <gtest/gtest.h>

namespace holocap {
namespace {

Result<int> ParsePositive(int v) {
  if (v <= 0) return InvalidArgumentError("value must be positive");
  return v;
}

Result<int> Doubled(int v) {
  HOLOCAP_ASSIGN_OR_RETURN(int x, ParsePositive(v));
  return 2 * x;
}

Status CheckBoth(int a, int b) {
  HOLOCAP_RETURN_IF_ERROR(ParsePositive(a).status());
  HOLOCAP_RETURN_IF_ERROR(ParsePositive(b).status().WithContext("second"));
  return OkStatus();
}

TEST(StatusTest, DefaultIsOk) {
  const Status s;
  EXPECT_TRUE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kOk);
  EXPECT_EQ(s.ToString(), "ok");
}

TEST(StatusTest, ErrorCarriesCodeAndMessage) {
  const Status s = NotFoundError("rig.yaml: no such file");
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kNotFound);
  EXPECT_EQ(s.ToString(), "not found: rig.yaml: no such file");
}

TEST(StatusTest, AssignOrReturnPropagatesValueAndError) {
  ASSERT_TRUE(Doubled(4).ok());
  EXPECT_EQ(*Doubled(4), 8);
  const Result<int> bad = Doubled(-1);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(bad.status().message(), "value must be positive");
}

TEST(StatusTest, ReturnIfErrorStopsAtFirstFailureWithContext) {
  EXPECT_TRUE(CheckBoth(1, 2).ok());
  EXPECT_EQ(CheckBoth(1, -2).message(), "second: value must be positive");
  EXPECT_EQ(CheckBoth(-1, -2).message(), "value must be positive");
}

TEST(StatusTest, ResultFromOkStatusBecomesInternalError) {
  const Result<int> r = OkStatus();
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInternal);
}

TEST(StatusDeathTest, ValueOfErrorAborts) {
  const Result<int> r = NotFoundError("gone");
  EXPECT_DEATH((void)r.value(), "not found: gone");
}

}  // namespace
}  // namespace holocap
