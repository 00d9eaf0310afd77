// `holocap merge`: reconstruction folders of disjoint frame ranges join into one take, byte for
// byte; overlapping, mismatched or broken parts are refused with the file and field named, and
// nothing is written under the output's manifest name then.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>

#include "core/mesh.h"
#include "core/mesh_manifest.h"
#include "core/ply_io.h"
#include "support/test_env.h"

namespace holocap {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

TriangleMesh Tetrahedron(float shift) {
  TriangleMesh m;
  m.vertices = {{shift, 0, 0}, {shift + 1, 0, 0}, {shift, 1, 0}, {shift, 0, 1}};
  m.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  return m;
}

// A reconstruct-like part: frames [first, first + n) as PLY, manifest.json and report.json.
void MakePart(const fs::path& dir, int first, int n, double fps = 30, const std::string& sequence = "/takes/a",
              bool report = true) {
  fs::create_directories(dir / "mesh");
  MeshManifest m;
  m.fps = fps;
  nlohmann::json frames = nlohmann::json::array();
  for (int f = first; f < first + n; ++f) {
    const std::string file = fmt::format("mesh/{:06d}.ply", f);
    ASSERT_OK(WritePly(Tetrahedron(static_cast<float>(f)), (dir / file).string()));
    m.frames.push_back({f, file});
    frames.push_back({{"frame", f}, {"tracking", f == first ? "OK" : "DEGRADED"}, {"file", file}});
  }
  ASSERT_OK(WriteMeshManifest(m, (dir / "manifest.json").string()));
  if (!report) return;
  const nlohmann::json r = {{"format", "holocap-reconstruct-report"}, {"version", 1},       {"sequence", sequence},
                            {"frames_processed", n},                  {"frames_ok", 1},     {"frames_degraded", n - 1},
                            {"frames_lost", 0},                       {"frames_reinit", 0}, {"frames_skipped", 0},
                            {"key_frames", 1},                        {"peak_rss_mb", 100.0 + first},
                            {"frames", frames}};
  testing::WriteFile(dir / "report.json", r.dump(1));
}

TEST(MergeCommandTest, DisjointPartsJoinIntoOneTakeByteForByte) {
  testing::ScratchDir dir("holocap-merge");
  MakePart(dir / "b", 3, 2);  // given first: the merge orders by frame, not by part
  MakePart(dir / "a", 0, 3);
  const testing::CommandRun r =
      testing::RunHolocap("merge --out " + (dir / "out").string() + " " + (dir / "b").string() + " " + (dir / "a").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_OK_AND_ASSIGN(MeshManifest m, ReadMeshManifest((dir / "out/manifest.json").string()));
  ASSERT_EQ(m.frames.size(), 5u);
  EXPECT_EQ(m.fps, 30);
  for (int f = 0; f < 5; ++f) {
    EXPECT_EQ(m.frames[f].frame, f);
    const std::string file = fmt::format("mesh/{:06d}.ply", f);
    EXPECT_EQ(m.frames[f].file, file);
    const fs::path src = dir / (f < 3 ? "a" : "b") / file;
    EXPECT_TRUE(testing::ReadFile(dir / "out" / file) == testing::ReadFile(src)) << file;
  }
  const nlohmann::json report = nlohmann::json::parse(testing::ReadFile(dir / "out/report.json"));
  EXPECT_EQ(report["frames_processed"], 5);
  EXPECT_EQ(report["frames_ok"], 2);
  EXPECT_EQ(report["frames_degraded"], 3);
  EXPECT_EQ(report["key_frames"], 2);
  EXPECT_EQ(report["peak_rss_mb"], 103.0);
  ASSERT_EQ(report["frames"].size(), 5u);
  for (int f = 0; f < 5; ++f) EXPECT_EQ(report["frames"][f]["frame"], f);
  EXPECT_EQ(report["parts"].size(), 2u);
  for (const auto& e : fs::directory_iterator(dir / "out/mesh"))
    EXPECT_NE(e.path().extension(), ".tmp") << "a temporary file was left: " << e.path();
}

TEST(MergeCommandTest, OverlappingOrMismatchedPartsAreRefusedAndNothingIsListed) {
  testing::ScratchDir dir("holocap-merge-bad");
  MakePart(dir / "a", 0, 3);
  MakePart(dir / "overlap", 2, 2);
  MakePart(dir / "fps", 10, 2, /*fps=*/25);
  MakePart(dir / "other", 20, 2, 30, "/takes/b");
  const std::string out = (dir / "out").string();

  testing::CommandRun r = testing::RunHolocap("merge --out " + out + " " + (dir / "a").string() + " " + (dir / "overlap").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("overlap/manifest.json: frames[0].frame: 2 is also in"));
  EXPECT_THAT(r.err, HasSubstr("disjoint --frames"));
  EXPECT_FALSE(fs::exists(dir / "out/manifest.json"));

  r = testing::RunHolocap("merge --out " + out + " " + (dir / "a").string() + " " + (dir / "fps").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("fps/manifest.json: fps: 25"));

  r = testing::RunHolocap("merge --out " + out + " " + (dir / "a").string() + " " + (dir / "other").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("other/report.json: sequence: /takes/b but"));
  EXPECT_THAT(r.err, HasSubstr("a/report.json has /takes/a"));
  EXPECT_FALSE(fs::exists(dir / "out/manifest.json"));

  // A part that is not an output folder, and a manifest that lists a missing mesh.
  r = testing::RunHolocap("merge --out " + out + " " + (dir / "a").string() + " " + (dir / "nothing").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("nothing/manifest.json"));
  fs::remove(dir / "a/mesh/000001.ply");
  r = testing::RunHolocap("merge --out " + out + " " + (dir / "a").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("a/manifest.json: frames[1].file"));
  EXPECT_THAT(r.err, HasSubstr("does not exist"));

  // A report that is not JSON, or whose counts are not integers.
  MakePart(dir / "broken", 30, 1);
  testing::WriteFile(dir / "broken/report.json", "{\n  \"format\": \"holocap-reconstruct-report\",\n  \"frames\": [\n");
  r = testing::RunHolocap("merge --out " + out + " " + (dir / "broken").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("broken/report.json:4: malformed JSON"));
  MakePart(dir / "typed", 40, 1);
  nlohmann::json typed = nlohmann::json::parse(testing::ReadFile(dir / "typed/report.json"));
  typed["frames_ok"] = "one";
  testing::WriteFile(dir / "typed/report.json", typed.dump());
  r = testing::RunHolocap("merge --out " + out + " " + (dir / "typed").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("typed/report.json: frames_ok: expected an integer"));
  EXPECT_FALSE(fs::exists(dir / "out/manifest.json"));

  // The output may not be one of the parts.
  r = testing::RunHolocap("merge --out " + (dir / "overlap").string() + " " + (dir / "overlap").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("is one of the parts"));
}

TEST(MergeCommandTest, PartsWithoutReportsMergeMeshesOnly) {
  testing::ScratchDir dir("holocap-merge-noreport");
  MakePart(dir / "a", 0, 2, 30, "/takes/a", /*report=*/false);
  MakePart(dir / "b", 2, 2, 30, "/takes/a", /*report=*/false);
  const testing::CommandRun r =
      testing::RunHolocap("merge --out " + (dir / "out").string() + " " + (dir / "a").string() + " " + (dir / "b").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_OK_AND_ASSIGN(MeshManifest m, ReadMeshManifest((dir / "out/manifest.json").string()));
  EXPECT_EQ(m.frames.size(), 4u);
  EXPECT_FALSE(fs::exists(dir / "out/report.json"));
  // Merging again into a folder that holds an earlier merge's report drops that stale report.
  testing::WriteFile(dir / "out/report.json", "{}");
  ASSERT_EQ(testing::RunHolocap("merge --out " + (dir / "out").string() + " " + (dir / "a").string()).exit_code, 0);
  EXPECT_FALSE(fs::exists(dir / "out/report.json"));
}

}  // namespace
}  // namespace holocap
