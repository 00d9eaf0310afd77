// Runs the real `holocap eval` on a small sequence and reconstruction folder written here, with
// known answers: GT against itself gives 0, GT offset 2 mm along its normals gives about 2 mm, and
// a rigidly moved copy of the GT trajectory gives ATE 0.
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include <cstdlib>

#include "capture/sequence.h"
#include "core/mesh_manifest.h"
#include "core/ply_io.h"
#include "core/trajectory.h"
#include "support/test_env.h"
#include "tests/core/test_meshes.h"

namespace holocap {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using nlohmann::json;

using testing::CommandRun;
using testing::RunHolocap;

constexpr int kFrames = 3;

// A sphere that moves each frame (same vertex count and order in every frame).
TriangleMesh GroundTruth(int frame) {
  return testing::MakeIcosphere(0.4, 4, Eigen::Vector3d(0.05 * frame, 1.0, -0.02 * frame));
}

std::vector<TimedPose> GroundTruthPoses() {
  std::vector<TimedPose> poses;
  for (int i = 0; i < kFrames * 10; ++i) {
    TimedPose p;
    p.timestamp_s = i / 30.0;
    p.world_T_sensor = MakeTransform(Eigen::Vector3d(0, 0.02 * i, 0.01 * i), Eigen::Vector3d(0.1 * i, 1.5, 2.0));
    poses.push_back(p);
  }
  return poses;
}

// SEQ of `rig` whose frames are all dropped (no images needed), with GT meshes, and with the GT
// trajectory when `trajectory` (a moving-sensor take; without it the rig is fixed).
void WriteSequence(const fs::path& dir, const calib::Rig& rig, bool trajectory) {
  capture::SequenceInfo info;
  info.name = "eval-test";
  info.fps = 30;
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<capture::SequenceWriter> writer, capture::SequenceWriter::Create(dir, info, rig));
  for (int f = 0; f < kFrames; ++f) {
    capture::FrameSet set;
    set.index = f;
    set.rig_time_ns = f * 33'333'333;
    ASSERT_OK(writer->WriteFrameSet(set));
    ASSERT_OK(writer->WriteGroundTruthMesh(f, GroundTruth(f)));
  }
  if (trajectory) ASSERT_OK(writer->WriteGroundTruthTrajectory(GroundTruthPoses()));
  ASSERT_OK(writer->Finish());
}

// One small sensor, with the trajectory.
void WriteSequence(const fs::path& dir) {
  calib::Sensor s;
  s.id = "bar0";
  s.serial = "SIM-0000";
  s.depth = CameraModel::Pinhole(64, 48, 50, 50, 32, 24);
  s.color = CameraModel::Pinhole(64, 48, 50, 50, 32, 24);
  calib::Rig rig;
  rig.sensors.push_back(s);
  WriteSequence(dir, rig, /*trajectory=*/true);
}

// OUT with manifest.json and one mesh per frame: the GT moved `offset_m` along its normals.
void WriteOutput(const fs::path& dir, double offset_m) {
  fs::create_directories(dir / "mesh");
  MeshManifest manifest;
  manifest.fps = 30;
  for (int f = 0; f < kFrames; ++f) {
    const std::string file = fmt::format("mesh/{:06d}.ply", f);
    ASSERT_OK(WritePly(testing::OffsetAlongNormals(GroundTruth(f), offset_m), (dir / file).string()));
    manifest.frames.push_back({f, file});
  }
  ASSERT_OK(WriteMeshManifest(manifest, (dir / "manifest.json").string()));
}

class EvalCommandTest : public ::testing::Test {
 protected:
  void SetUp() override { ASSERT_NO_FATAL_FAILURE(WriteSequence(scratch_ / "seq")); }
  std::string Path(const std::string& name) const { return (scratch_ / name).string(); }
  testing::ScratchDir scratch_{"holocap-eval"};
};

TEST_F(EvalCommandTest, GroundTruthAgainstItselfScoresZeroAndFullCompleteness) {
  ASSERT_NO_FATAL_FAILURE(WriteOutput(scratch_ / "out", 0.0));
  const CommandRun r = RunHolocap(fmt::format("eval --sequence {} --meshes {} --json {} --samples 4000", Path("seq"),
                                              Path("out"), Path("eval.json")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(testing::ReadFile(Path("eval.json")));
  ASSERT_EQ(j["frames"].size(), static_cast<size_t>(kFrames));
  for (const json& f : j["frames"]) {
    EXPECT_LT(f["accuracy_mm"]["max"].get<double>(), 1e-6);
    EXPECT_EQ(f["completeness"]["within_5mm"].get<double>(), 1.0);
    EXPECT_EQ(f["accuracy_mm"]["samples"].get<int>(), 4000);
  }
  EXPECT_EQ(j["overall"]["accuracy_mm"]["samples"].get<int>(), 4000 * kFrames);
  EXPECT_THAT(r.out, HasSubstr("overall"));
}

TEST_F(EvalCommandTest, TwoMillimetreOffsetScoresTwoMillimetres) {
  ASSERT_NO_FATAL_FAILURE(WriteOutput(scratch_ / "out", 0.002));
  const CommandRun r = RunHolocap(fmt::format("eval --sequence {} --meshes {} --json {} --samples 4000", Path("seq"),
                                              Path("out"), Path("eval.json")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(testing::ReadFile(Path("eval.json")));
  EXPECT_EQ(j["format"], "holocap-eval");
  ASSERT_EQ(j["frames"].size(), static_cast<size_t>(kFrames));
  for (int f = 0; f < kFrames; ++f) {
    const json& fj = j["frames"][f];
    EXPECT_EQ(fj["frame"].get<int>(), f);
    EXPECT_EQ(fj["file"].get<std::string>(), fmt::format("mesh/{:06d}.ply", f));
    EXPECT_NEAR(fj["accuracy_mm"]["mean"].get<double>(), 2.0, 0.1) << f;
    EXPECT_NEAR(fj["accuracy_mm"]["median"].get<double>(), 2.0, 0.1) << f;
    EXPECT_NEAR(fj["accuracy_mm"]["p95"].get<double>(), 2.0, 0.1) << f;
    EXPECT_EQ(fj["completeness"]["within_5mm"].get<double>(), 1.0);
    EXPECT_EQ(fj["completeness"]["within_10mm"].get<double>(), 1.0);
  }
  EXPECT_NEAR(j["overall"]["accuracy_mm"]["mean"].get<double>(), 2.0, 0.1);
  EXPECT_NEAR(j["overall"]["accuracy_mm"]["rms"].get<double>(), 2.0, 0.1);
  EXPECT_TRUE(j["trajectory"].is_null());
  // The table shows the same overall mean.
  EXPECT_THAT(r.out, HasSubstr(fmt::format("{:.3f}", j["overall"]["accuracy_mm"]["mean"].get<double>())));
}

TEST_F(EvalCommandTest, RigidlyMovedTrajectoryHasZeroAteAndRpe) {
  ASSERT_NO_FATAL_FAILURE(WriteOutput(scratch_ / "out", 0.0));
  const Transform offset = MakeTransform(Eigen::Vector3d(0.2, -0.5, 1.0), Eigen::Vector3d(3, 0, -1));
  std::vector<TimedPose> est;
  for (const TimedPose& p : GroundTruthPoses()) est.push_back({p.timestamp_s, offset * p.world_T_sensor});
  ASSERT_OK(WriteTumTrajectory(est, Path("est.txt")));
  const CommandRun r = RunHolocap(fmt::format("eval --sequence {} --meshes {} --json {} --samples 500 --trajectory {}",
                                              Path("seq"), Path("out"), Path("eval.json"), Path("est.txt")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(testing::ReadFile(Path("eval.json")));
  ASSERT_TRUE(j["trajectory"].is_object());
  EXPECT_EQ(j["trajectory"]["pairs"].get<int>(), kFrames * 10);
  EXPECT_LT(j["trajectory"]["ate_m"]["rmse"].get<double>(), 1e-9);
  EXPECT_LT(j["trajectory"]["rpe"]["translation_rmse_m"].get<double>(), 1e-9);
  EXPECT_LT(j["trajectory"]["rpe"]["rotation_rmse_deg"].get<double>(), 1e-6);
  EXPECT_THAT(r.out, HasSubstr("ATE RMSE"));
}

TEST_F(EvalCommandTest, BadManifestAndMissingMeshExitOneNamingTheField) {
  ASSERT_NO_FATAL_FAILURE(WriteOutput(scratch_ / "out", 0.0));
  testing::WriteFile(Path("out/manifest.json"),
                     R"({"format":"holocap-meshes","version":1,"fps":30,"frames":[{"frame":0,"file":7}]})");
  CommandRun r = RunHolocap(fmt::format("eval --sequence {} --meshes {}", Path("seq"), Path("out")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("manifest.json: frames[0].file: expected a string"));

  testing::WriteFile(Path("out/manifest.json"),
                     R"({"format":"holocap-meshes","version":1,"fps":30,"frames":[{"frame":0,"file":"mesh/gone.ply"}]})");
  r = RunHolocap(fmt::format("eval --sequence {} --meshes {}", Path("seq"), Path("out")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("frames[0].file"));
  EXPECT_THAT(r.err, HasSubstr("gone.ply"));

  testing::WriteFile(Path("out/manifest.json"),
                     R"({"format":"holocap-meshes","version":1,"fps":30,"frames":[{"frame":9,"file":"mesh/000000.ply"}]})");
  r = RunHolocap(fmt::format("eval --sequence {} --meshes {}", Path("seq"), Path("out")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.err, HasSubstr("frames[0].frame: 9 is not a frame"));

  EXPECT_EQ(RunHolocap(
      fmt::format("eval --sequence {}", Path("seq"))).exit_code, 2);  // neither --meshes nor --trajectory
  EXPECT_EQ(RunHolocap(
      fmt::format("eval --sequence {} --meshes {} --samples 0", Path("seq"), Path("out"))).exit_code, 2);
}

// A fixed rig (no trajectory): one depth camera 2 m in front of the sphere, and an output that
// keeps only the sphere's near half. The observed surface is the cap within 75° incidence, about
// 64° around the pole facing the camera ((1 − cos 64°) / 2 ≈ 28 % of the sphere); all of it lies in
// the kept half, so it is complete, while of the unobserved rest only the kept belt (64°–90°,
// ≈ 0.22 / 0.72 of it) is within 5 mm.
TEST(EvalObservedSurfaceTest, CompletenessIsSplitIntoTheSurfaceTheRigObservesAndTheRest) {
  testing::ScratchDir dir("holocap-eval-observed");
  calib::Sensor s;
  s.id = "bar0";
  s.serial = "SIM-0000";
  s.depth = CameraModel::Pinhole(320, 240, 250, 250, 159.5, 119.5);
  s.color = s.depth;
  const Eigen::Vector3d camera(0.05, 1.0, 2.0);
  s.world_T_depth.linear() = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()).toRotationMatrix();  // looks along -z
  s.world_T_depth.translation() = camera;
  calib::Rig rig;
  rig.sensors.push_back(s);
  ASSERT_NO_FATAL_FAILURE(WriteSequence(dir / "seq", rig, /*trajectory=*/false));
  fs::create_directories(dir / "out/mesh");
  MeshManifest manifest;
  manifest.fps = 30;
  for (int f = 0; f < kFrames; ++f) {
    const TriangleMesh gt = GroundTruth(f);
    const Eigen::Vector3d centre(0.05 * f, 1.0, -0.02 * f);
    TriangleMesh near = gt;
    near.triangles.clear();
    for (const Eigen::Vector3i& t : gt.triangles) {
      const Eigen::Vector3d c =
          (gt.vertices[t[0]] + gt.vertices[t[1]] + gt.vertices[t[2]]).cast<double>() / 3.0;
      if ((c - centre).dot(camera - centre) > 0) near.triangles.push_back(t);
    }
    const std::string file = fmt::format("mesh/{:06d}.ply", f);
    ASSERT_OK(WritePly(near, (dir / "out" / file).string()));
    manifest.frames.push_back({f, file});
  }
  ASSERT_OK(WriteMeshManifest(manifest, (dir / "out/manifest.json").string()));

  const CommandRun r = RunHolocap(fmt::format("eval --sequence {} --meshes {} --json {} --samples 6000",
                                              (dir / "seq").string(), (dir / "out").string(),
                                           (dir / "eval.json").string()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(testing::ReadFile(dir / "eval.json"));
  for (const json& f : j["frames"]) {
    const json& o = f["completeness"]["observed"];
    ASSERT_TRUE(o.is_object()) << f.dump();
    EXPECT_NEAR(o["fraction_of_surface"].get<double>(), 0.28, 0.03);
    EXPECT_GE(o["within_5mm"].get<double>(), 0.999);
    EXPECT_NEAR(o["unobserved_within_5mm"].get<double>(), 0.30, 0.05);
    EXPECT_EQ(o["samples"].get<int>() + o["unobserved_samples"].get<int>(), 6000);
  }
  const json& overall = j["overall"]["completeness"]["observed"];
  EXPECT_NEAR(overall["fraction_of_surface"].get<double>(), 0.28, 0.03);
  EXPECT_GE(overall["within_5mm"].get<double>(), 0.999);
  // The overall completeness is the mix of the two parts.
  const double mixed = overall["fraction_of_surface"].get<double>() * overall["within_5mm"].get<double>() +
                       (1 - overall["fraction_of_surface"].get<double>()) * overall["unobserved_within_5mm"].get<double>();
  EXPECT_NEAR(j["overall"]["completeness"]["within_5mm"].get<double>(), mixed, 1e-9);
  EXPECT_THAT(r.out, HasSubstr("completeness of the GT surface the rig observes"));
}

}  // namespace
}  // namespace holocap
