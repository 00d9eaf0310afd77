// Runs the real `holocap align` on a tiny simulated CesiumMan take (the demo's small studio, 3
// frames, sensor noise on): the JSON has the documented fields (the data fit and the recovery
// retry's outcome among them), the warped key mesh of frame 0
// lands within the #5 targets (2 mm mean / 5 mm p95) of frame 1's ground truth on both backends,
// and bad arguments give exit 2 (usage) or 1 (runtime) with a message naming the option.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <memory>
#include <string>

#include "support/test_env.h"

namespace holocap {
namespace {

using ::testing::HasSubstr;
using nlohmann::json;

using testing::CommandRun;
using testing::RunHolocap;

class AlignCommandTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    scratch_ = new testing::ScratchDir("holocap-align-seq");
    sequence_ = (*scratch_ / "seq").string();
    const std::string rig = (testing::SourceDir() / "configs/rig/studio8-small.yaml").string();
    const CommandRun r = RunHolocap("-q simulate --rig " + rig + " --subject cesiumman --frames 3 --out " + sequence_);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  static void TearDownTestSuite() {
    delete scratch_;
    scratch_ = nullptr;
  }
  static testing::ScratchDir* scratch_;
  static std::string sequence_;
};

testing::ScratchDir* AlignCommandTest::scratch_ = nullptr;
std::string AlignCommandTest::sequence_;

TEST_F(AlignCommandTest, JsonReportsTheSolveAndLandsWithinTheTargets) {
  for (const char* backend : {"device", "host"}) {
    SCOPED_TRACE(backend);
    // The host backend runs with the retry off (`--set recovery_min_fit=0`): the switch is tested,
    // and the CHOLMOD solves stay few under AddressSanitizer.
    const bool host = std::string(backend) == "host";
    const CommandRun r = RunHolocap("-q align --sequence " + sequence_ + " --frame 0 --to 1 --json --samples 8000 --backend " +
                                    backend + (host ? " --set recovery_min_fit=0" : ""));
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const json j = json::parse(r.out);  // one object, nothing else on stdout
    for (const char* field : {"mean_mm", "p95_mm", "iterations", "converged", "ms", "before", "after", "passes"})
      EXPECT_TRUE(j.contains(field)) << field;
    EXPECT_EQ(j["format"], "holocap-align");
    EXPECT_EQ(j["backend"], backend);
    EXPECT_TRUE(j["converged"].is_boolean());
    const int iterations = j["iterations"].get<int>();
    EXPECT_GT(iterations, 0);
    // The default schedule, plus align's recovery retry when the fit is below 0.975, run twice:
    // 10 + 16 + 2, and 4 correspondence-first iterations then the same. On this sparse GT key
    // (3 273 vertices) the fit reads ~0.92, the retries run and one is kept only if it fits better.
    const json& recovery = j["recovery"];
    const double fit = j["data_fit"].get<double>();
    EXPECT_GT(fit, 0.5);
    EXPECT_LE(fit, 1.0);
    EXPECT_EQ(recovery["tried"].get<bool>(), !host && fit < 0.975);
    EXPECT_LE(iterations, 3 + 2 + 2 + (recovery["tried"].get<bool>() ? 2 * (10 + 16 + 2) + 4 : 0));
    if (recovery["kept"].get<bool>()) {
      EXPECT_GT(recovery["fit"].get<double>(), fit);
    } else {
      EXPECT_FALSE(recovery["pairs_first"].get<bool>());
    }
    // The correspondence-first pass is reported exactly when the kept retry ran it.
    EXPECT_EQ(j["passes"].contains("pairs"), recovery["pairs_first"].get<bool>());
    // The second hypothesis (the backward association at 20 cm, the whole track again from the
    // same start) runs exactly when the first one's fit stays below 0.975, and its warp is kept
    // exactly when it fits better; the reported passes and fit are then its own.
    const json& reach = j["reach"];
    EXPECT_EQ(reach["gate_m"].get<double>(), 0.2f);
    const double first_fit = reach["first_fit"].get<double>(), wide_fit = reach["fit"].get<double>();
    const double kept_fit = recovery["kept"].get<bool>() ? recovery["fit"].get<double>() : fit;
    if (reach["tried"].get<bool>()) {
      EXPECT_FALSE(host);
      EXPECT_LT(first_fit, 0.975);
      EXPECT_EQ(reach["kept"].get<bool>(), wide_fit > first_fit);
      EXPECT_DOUBLE_EQ(kept_fit, std::max(first_fit, wide_fit));
      EXPECT_GT(reach["other_ms"].get<double>(), 0.0);
    } else {
      EXPECT_FALSE(reach["kept"].get<bool>());
      EXPECT_TRUE(host || kept_fit >= 0.975) << kept_fit;
    }
    EXPECT_GT(j["ms"].get<double>(), 0.0);
    EXPECT_EQ(j["failure"], "");
    const double mean = j["mean_mm"].get<double>(), p95 = j["p95_mm"].get<double>();
    std::printf("  %s: before mean %.2f p95 %.2f mm; after mean %.2f p95 %.2f mm; %d iterations, %.0f ms; fit %.4f, "
                "20 cm reach %s (%.4f → %.4f, %s)\n",
                backend, j["before"]["mean_mm"].get<double>(), j["before"]["p95_mm"].get<double>(), mean, p95,
                iterations, j["ms"].get<double>(), kept_fit, reach["tried"].get<bool>() ? "tried" : "not tried",
                first_fit, wide_fit, reach["kept"].get<bool>() ? "kept" : "not kept");
    EXPECT_LT(mean, 2.0) << "issue #5 target";
    EXPECT_LT(p95, 5.0) << "issue #5 target";
    EXPECT_LT(mean, j["before"]["mean_mm"].get<double>());
    EXPECT_GT(j["pairs"]["forward"].get<int>(), 0);
    EXPECT_GT(j["pairs"]["backward"].get<int>(), 0);
  }
}

// --correspondences gt pairs every observed vertex with its true position (the take's shared vertex
// order): with only those pairs (no data term, no rigid pre-alignment) the solve drives the warped
// key toward the target, and "tracking" through frame 1 (--track) reads frame 1's ground truth.
TEST_F(AlignCommandTest, GroundTruthCorrespondencesPullTheKeyOntoTheTarget) {
  for (const char* mode : {"", " --track"}) {
    SCOPED_TRACE(mode);
    const CommandRun r = RunHolocap("-q align --sequence " + sequence_ + " --frame 0 --to 2 --json --samples 8000 " +
                                    "--correspondences gt --schedule 6,0,0 --set data_weight=0 --set rigid_iterations=0" +
                                    mode);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const json j = json::parse(r.out);
    EXPECT_EQ(j["correspondences"], "gt");
    EXPECT_GT(j["pairs"]["source"].get<int>(), 1000);  // CesiumMan's GT: 3 273 vertices
    const double before = j["before"]["vertex_mean_mm"].get<double>(), after = j["after"]["vertex_mean_mm"].get<double>();
    std::printf("  gt%s: per-vertex mean %.2f -> %.2f mm, surface mean %.2f mm, %d pairs\n", mode, before, after,
                j["mean_mm"].get<double>(), j["pairs"]["source"].get<int>());
    EXPECT_LT(after, 0.5 * before);
  }
}

// --subdivide N keeps the surface and the vertex order: the key grows 4× per step (plus the
// edge midpoints), the error of the unwarped key against the target is the same surface distance,
// and the denser key gets a denser ED graph (more 4 cm cubes hold 5 vertices).
TEST_F(AlignCommandTest, SubdivisionKeepsTheSurfaceAndDensifiesTheGraph) {
  auto run = [&](const std::string& extra) {
    const CommandRun r = RunHolocap("-q align --sequence " + sequence_ +
                                    " --frame 0 --to 1 --json --samples 8000 --schedule 1,0,0 " + extra);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return r.exit_code == 0 ? json::parse(r.out) : json::object();
  };
  const json plain = run(""), dense = run("--subdivide 1");
  ASSERT_TRUE(plain.contains("graph") && dense.contains("graph"));
  const int v0 = plain["graph"]["vertices"].get<int>(), v1 = dense["graph"]["vertices"].get<int>();
  EXPECT_GT(v1, 3 * v0);  // V + E, E ≈ 1.5 F ≈ 3 V on a closed mesh
  EXPECT_GT(dense["graph"]["nodes"].get<int>(), plain["graph"]["nodes"].get<int>());
  // Before any warp both keys are the same surface: the sampled surface distance agrees closely and
  // the per-vertex distance (same vertex order in key and target) exists for both.
  const double s0 = plain["before"]["mean_mm"].get<double>(), s1 = dense["before"]["mean_mm"].get<double>();
  std::printf("  subdivide 0 / 1: %d / %d vertices, %d / %d nodes, unwarped surface mean %.3f / %.3f mm\n", v0, v1,
              plain["graph"]["nodes"].get<int>(), dense["graph"]["nodes"].get<int>(), s0, s1);
  EXPECT_NEAR(s1, s0, 0.05 * s0);
  // Key and target subdivide alike: a midpoint moves by the mean of its ends' motions, so the
  // per-vertex distance stays of the plain key's size (a scrambled order would give decimetres).
  ASSERT_TRUE(dense["before"].contains("vertex_mean_mm"));
  EXPECT_LT(dense["before"]["vertex_mean_mm"].get<double>(), 2.0 * plain["before"]["vertex_mean_mm"].get<double>());
  EXPECT_EQ(RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 1 --subdivide 9").exit_code, 2);
}

TEST_F(AlignCommandTest, HumanSummaryByDefault) {
  const CommandRun r = RunHolocap("-q align --sequence " + sequence_ + " --frame 1 --to 2 --correspondences prediction "
                                  "--schedule 2,1,1 --samples 4000");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("align: after:"));
  EXPECT_THAT(r.out, HasSubstr("prediction correspondences"));
}

TEST_F(AlignCommandTest, BadArgumentsAreUsageOrRuntimeErrors) {
  // "learned" is accepted (issue #11); without its model file it is a runtime error naming the file.
  ASSERT_EQ(setenv("HOLOCAP_CORR_MODEL", "/nonexistent/corr.bin", 1), 0);
  const CommandRun learned = RunHolocap(
      "align --sequence " + sequence_ + " --frame 0 --to 1 --correspondences learned");
  unsetenv("HOLOCAP_CORR_MODEL");
  EXPECT_EQ(learned.exit_code, 1);
  EXPECT_THAT(learned.err, HasSubstr("/nonexistent/corr.bin"));
  EXPECT_EQ(RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 1 --correspondences magic").exit_code, 2);
  const CommandRun bad_set = RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 1 --set learned_ratio=2");
  EXPECT_EQ(bad_set.exit_code, 1);
  EXPECT_THAT(bad_set.err, HasSubstr("ratio"));
  // A bad graph setting is refused as a --set error (before the graph is built), naming its option.
  const CommandRun bad_graph = RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 1 --set geodesic_ratio=0.5");
  EXPECT_EQ(bad_graph.exit_code, 1);
  EXPECT_THAT(bad_graph.err, HasSubstr("--set: BuildGraphOptions.max_geodesic_ratio = 0.5"));
  const CommandRun bad_reach = RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 1 --set wide_reach_m=-0.2");
  EXPECT_EQ(bad_reach.exit_code, 1);
  EXPECT_THAT(bad_reach.err, HasSubstr("--set wide_reach_m=-0.2"));
  EXPECT_EQ(RunHolocap("align --sequence " + sequence_ + " --frame 0").exit_code, 2);  // --to missing
  EXPECT_EQ(RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 1 --backend gpu").exit_code, 2);
  EXPECT_EQ(RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 1 --node-spacing 0").exit_code, 2);
  EXPECT_EQ(RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 1 --schedule 3,2").exit_code, 2);
  const CommandRun out_of_range = RunHolocap("align --sequence " + sequence_ + " --frame 0 --to 7");
  EXPECT_EQ(out_of_range.exit_code, 1);
  EXPECT_THAT(out_of_range.err, HasSubstr("--to 7"));
  const CommandRun missing = RunHolocap("align --sequence /nonexistent/seq --frame 0 --to 1");
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_THAT(missing.err, HasSubstr("/nonexistent/seq"));
}

}  // namespace
}  // namespace holocap
