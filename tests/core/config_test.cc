#include "core/config.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "support/test_env.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;

constexpr const char* kRig = R"(sensors:
  - id: bar0
    depth:
      size: [640, 576]
      K: [504.0, 504.0, 320.0, 288.0]
      unit_m: 0.001
  - id: bar1
    depth:
      size: [640, big]
      unit_m: millimetre
fps: 30
)";

TEST(ConfigTest, ReadsTypedValuesThroughDottedPaths) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse(kRig, "rig.yaml"));
  EXPECT_EQ(*c.root().Get<int>("fps"), 30);
  ASSERT_OK_AND_ASSIGN(ConfigNode sensors, c.root().Child("sensors"));
  ASSERT_TRUE(sensors.IsSequence());
  ASSERT_EQ(sensors.size(), 2u);
  ASSERT_OK_AND_ASSIGN(ConfigNode bar0, sensors.Element(0));
  EXPECT_EQ(*bar0.Get<std::string>("id"), "bar0");
  EXPECT_EQ(*bar0.Get<std::vector<double>>("depth.K"), (std::vector<double>{504, 504, 320, 288}));
  EXPECT_DOUBLE_EQ(*bar0.Get<double>("depth.unit_m"), 0.001);
  EXPECT_EQ(bar0.path(), "sensors[0]");
}

TEST(ConfigTest, WrongTypeNamesFileLineAndKey) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse(kRig, "configs/rig/test.yaml"));
  ASSERT_OK_AND_ASSIGN(ConfigNode bar1, c.root().Child("sensors")->Element(1));
  const Result<double> unit = bar1.Get<double>("depth.unit_m");
  ASSERT_FALSE(unit.ok());
  EXPECT_EQ(unit.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(unit.status().message(),
            "configs/rig/test.yaml:10:15: key 'sensors[1].depth.unit_m': expected a number, got 'millimetre'");
}

TEST(ConfigTest, WrongElementTypeNamesTheElement) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse(kRig, "rig.yaml"));
  const Result<std::vector<int>> size = c.root().Child("sensors")->Element(1)->Get<std::vector<int>>("depth.size");
  ASSERT_FALSE(size.ok());
  EXPECT_THAT(size.status().message(), HasSubstr("rig.yaml:9:"));
  EXPECT_THAT(size.status().message(), HasSubstr("key 'sensors[1].depth.size[1]': expected an integer, got 'big'"));
}

TEST(ConfigTest, MissingKeyNamesParentLineAndFullPath) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse(kRig, "rig.yaml"));
  ASSERT_OK_AND_ASSIGN(ConfigNode bar0, c.root().Child("sensors")->Element(0));
  const Result<double> range = bar0.Get<double>("depth.range_m");
  ASSERT_FALSE(range.ok());
  EXPECT_EQ(range.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(range.status().message(), "rig.yaml:4:7: missing key 'sensors[0].depth.range_m'");
  EXPECT_EQ(*bar0.GetOr<double>("depth.range_m", 5.0), 5.0);
}

TEST(ConfigTest, MalformedYamlReportsLine) {
  const Result<Config> c = Config::Parse("a: [1, 2\nb: 3\n", "bad.yaml");
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(c.status().message(), HasSubstr("bad.yaml:"));
  EXPECT_THAT(c.status().message(), HasSubstr("malformed YAML"));
}

TEST(ConfigTest, LoadMissingFileIsNotFound) {
  const Result<Config> c = Config::Load("/nonexistent/holocap.yaml");
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(c.status().message(), HasSubstr("/nonexistent/holocap.yaml"));
}

TEST(ConfigTest, LoadReadsFileAndNamesItInErrors) {
  testing::ScratchDir dir;
  testing::WriteFile(dir / "p.yaml", "fusion:\n  voxel_m: fine\n");
  ASSERT_OK_AND_ASSIGN(Config c, Config::Load((dir / "p.yaml").string()));
  const Result<double> v = c.root().Get<double>("fusion.voxel_m");
  ASSERT_FALSE(v.ok());
  EXPECT_EQ(v.status().message(), (dir / "p.yaml").string() + ":2:12: key 'fusion.voxel_m': expected a number, got 'fine'");
}

TEST(ConfigTest, OverrideSetsAndCreatesKeys) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse(kRig, "rig.yaml"));
  ASSERT_OK(c.ApplyOverride("fps=60"));
  ASSERT_OK(c.ApplyOverride("fusion.voxel_m=0.004"));
  ASSERT_OK(c.ApplyOverride("fusion.range=[0.3, 4.5]"));
  EXPECT_EQ(*c.root().Get<int>("fps"), 60);
  EXPECT_DOUBLE_EQ(*c.root().Get<double>("fusion.voxel_m"), 0.004);
  EXPECT_EQ(*c.root().Get<std::vector<double>>("fusion.range"), (std::vector<double>{0.3, 4.5}));
  // The rest of the document is untouched.
  EXPECT_EQ(*c.root().Child("sensors")->Element(0)->Get<std::string>("id"), "bar0");
  // Errors in overridden values say where they came from.
  ASSERT_OK(c.ApplyOverride("fps=fast"));
  EXPECT_EQ(c.root().Get<int>("fps").status().message(), "--set fps: key 'fps': expected an integer, got 'fast'");
}

TEST(ConfigTest, OverrideWithoutEqualsIsRejected) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse(kRig, "rig.yaml"));
  const Status s = c.ApplyOverride("fps");
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("expected key=value"));
}

TEST(ConfigTest, UnknownKeyIsReportedWithAlternatives) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse("fps: 30\nfsp: 31\n", "seq.yaml"));
  const Status s = c.root().CheckKnownKeys({"fps", "name"});
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(), "seq.yaml:2:1: unknown key 'fsp' (expected one of: fps, name)");
}

// An unknown key that came from --set is named as such, not by a line of the file.
TEST(ConfigTest, UnknownOverriddenKeyNamesTheOverride) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse("fps: 30\n", "seq.yaml"));
  ASSERT_OK(c.ApplyOverride("fsp=31"));
  EXPECT_EQ(c.root().CheckKnownKeys({"fps", "name"}).message(),
            "--set fsp: unknown key 'fsp' (expected one of: fps, name)");
}

// A validation message that starts with a key path is placed at that key: its line in the file,
// or the --set that gave it; one naming no key of the config gets the file and the overrides
// under the node (never the line of the document's first key), or the node's own place.
TEST(ConfigTest, LocatePlacesAValidationErrorAtItsKey) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse("# comment\nrefine:\n  steps: 40\n  range_m: 0.006\n", "r.yaml"));
  const Status bad_steps = InvalidArgumentError("refine.steps = 40: must be in [2, 16]");
  EXPECT_EQ(c.root().Locate(bad_steps).message(), "r.yaml:3:10: refine.steps = 40: must be in [2, 16]");
  EXPECT_EQ(c.root().Locate(bad_steps).code(), StatusCode::kInvalidArgument);
  ASSERT_OK_AND_ASSIGN(ConfigNode refine, c.root().Child("refine"));
  EXPECT_EQ(refine.Locate(bad_steps).message(), "r.yaml:3:10: refine.steps = 40: must be in [2, 16]");
  const Status unnamed = InvalidArgumentError("RefineOptions.x = 1: out of range");
  EXPECT_EQ(c.root().Locate(unnamed).message(), "r.yaml: RefineOptions.x = 1: out of range");
  EXPECT_EQ(refine.Locate(unnamed).message(), "r.yaml:3:3: key 'refine': RefineOptions.x = 1: out of range");
  EXPECT_OK(c.root().Locate(OkStatus()));

  ASSERT_OK(c.ApplyOverride("refine.steps=99"));
  const Status over = InvalidArgumentError("refine.steps = 99: must be in [2, 16]");
  EXPECT_EQ(c.root().Locate(over).message(), "--set refine.steps: refine.steps = 99: must be in [2, 16]");
  EXPECT_EQ(c.root().Locate(unnamed).message(), "r.yaml (with --set refine.steps): RefineOptions.x = 1: out of range");
}

TEST(ConfigTest, NonFiniteNumberIsRejected) {
  ASSERT_OK_AND_ASSIGN(Config c, Config::Parse("x: .nan\n", "a.yaml"));
  EXPECT_FALSE(c.root().Get<double>("x").ok());
}

}  // namespace
}  // namespace holocap
