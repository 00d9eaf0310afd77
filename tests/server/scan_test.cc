// End to end: `holocap simulate` renders a static subject moved rigidly in front of one fixed
// sensor — the same images a sensor moving around a static subject sees — and `holocap scan`
// must recover the sensor's trajectory in the subject's frame and its surface.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include <Eigen/Geometry>
#include <cstdlib>

#include "calib/rig_io.h"
#include "capture/sequence.h"
#include "capture/simulator/studio8_rig.h"
#include "core/check.h"
#include "core/mesh_distance.h"
#include "core/mesh_sampling.h"
#include "core/ply_io.h"
#include "core/trajectory.h"
#include "support/test_env.h"

namespace holocap {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

int Holocap(const std::string& args, std::string* err = nullptr) {
  const testing::CommandRun r = testing::RunHolocap(args);
  if (err) *err = r.err;
  return r.exit_code;
}

// A one-sensor rig: bar 2 of the small studio (320×288 depth, 1.3 m high, 2 m from the centre).
std::string WriteOneSensorRig(const fs::path& dir) {
  calib::Rig rig = capture::MakeStudio8Rig(capture::Studio8Size::kSmall);
  rig.sensors = {rig.sensors[2]};
  const std::string path = (dir / "rig1.yaml").string();
  HOLOCAP_CHECK_OK(calib::SaveRig(rig, path));
  return path;
}

// Truth: the subject moves by M(t) (recovered exactly from the ground-truth meshes, whose vertex i
// is the same material point in every frame), so in the subject's frame at t = 0 the sensor sits
// at M(t)⁻¹ · world_T_depth.
std::vector<TimedPose> TrueSensorTrajectory(const capture::SequenceReader& reader, int frames) {
  const Transform world_T_depth = reader.rig().sensors[0].world_T_depth;
  const TriangleMesh first = *reader.ReadGroundTruthMesh(0);
  Eigen::Matrix3Xd a(3, first.num_vertices());
  for (size_t i = 0; i < first.num_vertices(); ++i) a.col(i) = first.vertices[i].cast<double>();
  std::vector<TimedPose> poses;
  for (int f = 0; f < frames; ++f) {
    const TriangleMesh m = *reader.ReadGroundTruthMesh(f);
    Eigen::Matrix3Xd b(3, m.num_vertices());
    for (size_t i = 0; i < m.num_vertices(); ++i) b.col(i) = m.vertices[i].cast<double>();
    Transform motion;
    motion.matrix() = Eigen::umeyama(a, b, false);
    poses.push_back({reader.rows()[f].time_ns * 1e-9, motion.inverse() * world_T_depth});
  }
  return poses;
}

TEST(ScanTest, RecoversTrajectoryAndSurfaceOfARigidlyMovedSubject) {
  testing::ScratchDir dir("holocap-scan");
  const std::string rig = WriteOneSensorRig(dir.path());
  const std::string seq = (dir / "seq").string(), out = (dir / "out").string();
  constexpr int kFrames = 24;
  const std::string armadillo = (testing::SharedDataDir() / "3d-assets/scans/armadillo.obj").string();
  ASSERT_EQ(Holocap("-q simulate --rig " + rig + " --subject mesh:" + armadillo + ":rigid --floor off --frames " +
                std::to_string(kFrames) + " --out " + seq),
            0);
  std::string err;
  ASSERT_EQ(Holocap("-q scan --sequence " + seq + " --out " + out, &err), 0) << err;

  ASSERT_OK_AND_ASSIGN(auto reader, capture::SequenceReader::Open(seq));
  ASSERT_OK_AND_ASSIGN(std::vector<TimedPose> estimate, ReadTumTrajectory(out + "/trajectory.txt"));
  EXPECT_EQ(estimate.size(), static_cast<size_t>(kFrames)) << "every frame should be tracked";
  ASSERT_OK_AND_ASSIGN(AteResult ate, ComputeAte(TrueSensorTrajectory(*reader, kFrames), estimate));
  std::printf("scan ATE RMSE over %d frames: %.2f mm\n", kFrames, ate.rmse_m * 1e3);
  EXPECT_LT(ate.rmse_m, 0.005) << "issue target: ATE ≤ 5 mm on a simulated static scene";

  // The mesh is the subject at t = 0: its surface within a few voxels of the ground truth.
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ReadPly(out + "/mesh.ply"));
  ASSERT_GT(mesh.num_triangles(), 1000u);
  const TriangleMesh gt = *reader->ReadGroundTruthMesh(0);
  ASSERT_OK_AND_ASSIGN(MeshDistance distance, MeshDistance::Build(gt));
  ASSERT_OK_AND_ASSIGN(MeshSamples samples, SampleMeshSurface(mesh, {.num_samples = 20000, .seed = 1}));
  std::vector<double> d;
  for (const Eigen::Vector3d& p : samples.points) d.push_back(distance.Distance(p));
  std::sort(d.begin(), d.end());
  std::printf("scan mesh accuracy: median %.2f mm, p95 %.2f mm\n", d[d.size() / 2] * 1e3, d[d.size() * 95 / 100] * 1e3);
  EXPECT_LT(d[d.size() / 2], 0.003);

  const nlohmann::json report = nlohmann::json::parse(testing::ReadFile(out + "/report.json"));
  EXPECT_EQ(report["frames_tracked"].get<int>(), kFrames);
  EXPECT_EQ(report["frames"].size(), static_cast<size_t>(kFrames));
  EXPECT_GT(report["frames"][1]["stage_ms"]["track"].get<double>(), 0.0);
  EXPECT_GT(report["frames"][1]["icp_inliers"].get<int>(), 300);

  // The same scan with brick streaming forced on every frame (a tiny high-water mark) and an
  // active radius that cuts the subject: bricks leave for the host and come back as the subject
  // turns, and neither the trajectory nor the final mesh (device + host bricks) may suffer.
  const std::string streamed = (dir / "streamed").string();
  ASSERT_EQ(Holocap("-q scan --sequence " + seq + " --out " + streamed +
                        " --set streaming.active_radius_m=2.2 --set streaming.high_water=0.01",
                    &err),
            0)
      << err;
  const nlohmann::json sr = nlohmann::json::parse(testing::ReadFile(streamed + "/report.json"));
  int out_total = 0, in_total = 0;
  for (const auto& f : sr["frames"]) {
    out_total += f.value("streamed_out", 0);
    in_total += f.value("streamed_in", 0);
  }
  std::printf("streamed scan: %d bricks out, %d back in over %d frames; %lld on the host at the end\n", out_total,
              in_total, kFrames, static_cast<long long>(sr["host_bricks"].get<int64_t>()));
  EXPECT_GT(out_total, 0);
  EXPECT_GT(in_total, 0);
  ASSERT_OK_AND_ASSIGN(std::vector<TimedPose> streamed_estimate, ReadTumTrajectory(streamed + "/trajectory.txt"));
  ASSERT_OK_AND_ASSIGN(AteResult streamed_ate, ComputeAte(TrueSensorTrajectory(*reader, kFrames), streamed_estimate));
  std::printf("streamed scan ATE RMSE: %.2f mm\n", streamed_ate.rmse_m * 1e3);
  EXPECT_LT(streamed_ate.rmse_m, 0.005);
  ASSERT_OK_AND_ASSIGN(TriangleMesh streamed_mesh, ReadPly(streamed + "/mesh.ply"));
  ASSERT_OK_AND_ASSIGN(MeshSamples ss, SampleMeshSurface(streamed_mesh, {.num_samples = 20000, .seed = 1}));
  std::vector<double> sd;
  for (const Eigen::Vector3d& p : ss.points) sd.push_back(distance.Distance(p));
  std::sort(sd.begin(), sd.end());
  EXPECT_LT(sd[sd.size() / 2], 0.003);
  // The whole subject is there: about as many triangles as without streaming.
  EXPECT_GT(streamed_mesh.num_triangles(), mesh.num_triangles() * 9 / 10);
}

TEST(ScanTest, AllZeroDepthAndMissingFramesAreReportedAndTheScanContinues) {
  testing::ScratchDir dir("holocap-scan-bad");
  const std::string rig = WriteOneSensorRig(dir.path());
  const std::string clean = (dir / "clean").string(), bad = (dir / "bad").string(), out = (dir / "out").string();
  const std::string armadillo = (testing::SharedDataDir() / "3d-assets/scans/armadillo.obj").string();
  ASSERT_EQ(Holocap("-q simulate --rig " + rig + " --subject mesh:" + armadillo + ":rigid --floor off --frames 10 --out " + clean), 0);
  // Copy it through the sequence API with frame 3's depth all zero and frame 5 dropped.
  {
    ASSERT_OK_AND_ASSIGN(auto reader, capture::SequenceReader::Open(clean));
    ASSERT_OK_AND_ASSIGN(auto writer, capture::SequenceWriter::Create(bad, reader->info(), reader->rig()));
    for (int64_t f = 0; f < reader->info().frame_count; ++f) {
      ASSERT_OK_AND_ASSIGN(capture::FrameSet set, reader->ReadFrameSet(f));
      if (f == 3) std::fill(set.frames[0].depth.counts.pixels().begin(), set.frames[0].depth.counts.pixels().end(), 0);
      if (f == 5) set.frames.clear();
      ASSERT_OK(writer->WriteFrameSet(set));
    }
    ASSERT_OK(writer->Finish());
  }
  std::string err;
  ASSERT_EQ(Holocap("scan --sequence " + bad + " --out " + out, &err), 0) << err;
  const nlohmann::json report = nlohmann::json::parse(testing::ReadFile(out + "/report.json"));
  const auto& frames = report["frames"];
  ASSERT_EQ(frames.size(), 10u);
  EXPECT_EQ(frames[3]["state"], "lost") << frames[3].dump();
  EXPECT_EQ(frames[5]["state"], "missing") << frames[5].dump();
  EXPECT_THAT(frames[5]["message"].get<std::string>(), HasSubstr("no frame from sensor"));
  for (int f : {1, 2, 4, 6, 7, 8, 9}) EXPECT_EQ(frames[f]["state"], "tracked") << "frame " << f << ": " << frames[f].dump();
  EXPECT_EQ(report["frames_lost"].get<int>(), 1);
  EXPECT_EQ(report["frames_missing"].get<int>(), 1);
  EXPECT_THAT(err, HasSubstr("frame 3: tracking lost"));
}

TEST(ScanTest, NanIntrinsicsAreAClearErrorNamingTheRigFile) {
  testing::ScratchDir dir("holocap-scan-nan");
  const std::string rig = WriteOneSensorRig(dir.path());
  const std::string seq = (dir / "seq").string();
  const std::string bunny = (testing::SharedDataDir() / "3d-assets/scans/bun_zipper.ply").string();
  ASSERT_EQ(Holocap("-q simulate --rig " + rig + " --subject mesh:" + bunny + ":rigid --floor off --frames 2 --out " + seq), 0);
  std::string yaml = testing::ReadFile(seq + "/rig.yaml");
  const size_t k = yaml.find("K: [");
  ASSERT_NE(k, std::string::npos);
  yaml.replace(k, yaml.find(']', k) - k, "K: [.nan, 252, 160, 144");  // fx = NaN
  testing::WriteFile(seq + "/rig.yaml", yaml);
  std::string err;
  EXPECT_EQ(Holocap("scan --sequence " + seq + " --out " + (dir / "out").string(), &err), 1);
  EXPECT_THAT(err, HasSubstr("rig.yaml:"));
  EXPECT_THAT(err, HasSubstr("K"));
}

}  // namespace
}  // namespace holocap
