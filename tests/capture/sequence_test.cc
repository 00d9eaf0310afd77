#include "capture/sequence.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "calib/rig_io.h"
#include "capture/image_io.h"
#include "support/test_env.h"
#include "test_sequences.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
using testing_support::SmallFrameSets;
using testing_support::SmallRig;
using testing_support::WriteSmallSequence;
namespace fs = std::filesystem;

TEST(SequenceTest, WriterThenReaderRoundTripsPixelsStampsAndDrops) {
  testing::ScratchDir dir;
  const calib::Rig rig = SmallRig();
  const std::vector<FrameSet> sets = SmallFrameSets(rig);
  ASSERT_OK(WriteSmallSequence(dir.path()));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SequenceReader> reader, SequenceReader::Open(dir.path()));
  EXPECT_EQ(reader->info().name, "small");
  EXPECT_EQ(reader->info().fps, 30.0);
  ASSERT_EQ(reader->info().frame_count, 3);
  ASSERT_EQ(reader->rig().sensors.size(), 2u);
  EXPECT_EQ(reader->rig().sensors[1].world_T_depth.matrix(), rig.sensors[1].world_T_depth.matrix());
  for (int64_t f = 0; f < 3; ++f) {
    ASSERT_OK_AND_ASSIGN(FrameSet got, reader->ReadFrameSet(f));
    const FrameSet& want = sets[f];
    EXPECT_EQ(got.index, f);
    EXPECT_EQ(got.rig_time_ns, want.rig_time_ns);
    ASSERT_EQ(got.frames.size(), want.frames.size()) << "frame " << f;
    for (size_t i = 0; i < want.frames.size(); ++i) {
      const Frame& a = want.frames[i];
      const Frame* b = got.ForSensor(a.sensor_index);
      ASSERT_NE(b, nullptr);
      EXPECT_EQ(b->stamp_ns, a.stamp_ns);
      EXPECT_EQ(b->depth.unit_m, a.depth.unit_m);
      EXPECT_EQ(b->depth.counts.pixels(), a.depth.counts.pixels());
      EXPECT_TRUE(b->color.pixels() == a.color.pixels());
      EXPECT_EQ(b->mask.pixels(), a.mask.pixels());
      EXPECT_EQ(b->mask.empty(), a.sensor_index != 0);
    }
  }
  ASSERT_OK_AND_ASSIGN(FrameSet dropped, reader->ReadFrameSet(1));
  EXPECT_EQ(dropped.ForSensor(1), nullptr);
  EXPECT_FALSE(reader->rows()[1].sensor_stamp_ns[1].has_value());
  EXPECT_FALSE(fs::exists(reader->DepthPath(1, 1)));
  const SequenceReader::CheckReport report = reader->Check({.deep = true});
  EXPECT_TRUE(report.ok()) << (report.problems.empty() ? "" : report.problems[0]);
  EXPECT_EQ(report.dropped_cells, 1);
  EXPECT_EQ(report.depth_images, 5);
  EXPECT_EQ(report.mask_images, 3);
  EXPECT_EQ(report.decoded_images, 5 + 5 + 3);
  EXPECT_EQ(reader->ReadFrameSet(3).status().code(), StatusCode::kNotFound);
}

TEST(SequenceTest, GroundTruthTrajectoryAndMeshRoundTrip) {
  testing::ScratchDir dir;
  const calib::Rig rig = SmallRig();
  SequenceInfo info;
  info.name = "gt";
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SequenceWriter> writer, SequenceWriter::Create(dir.path(), info, rig));
  std::vector<FrameSet> sets = SmallFrameSets(rig, 2);
  std::vector<TimedPose> poses;
  TriangleMesh mesh;
  mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0.5f}};
  mesh.triangles = {{0, 1, 2}};
  for (const FrameSet& s : sets) {
    ASSERT_OK(writer->WriteFrameSet(s));
    ASSERT_OK(writer->WriteGroundTruthMesh(s.index, mesh));
    poses.push_back({.timestamp_s = s.rig_time_ns / 1e9,
                     .world_T_sensor = MakeTransform({0.1 * s.index, -0.7, 2.9}, {0.1, 1.0 / 3, -2})});
  }
  ASSERT_OK(writer->WriteGroundTruthTrajectory(poses));
  ASSERT_OK(writer->Finish());
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SequenceReader> reader, SequenceReader::Open(dir.path()));
  EXPECT_TRUE(reader->HasGroundTruthMeshes());
  EXPECT_TRUE(reader->HasGroundTruthTrajectory());
  ASSERT_OK_AND_ASSIGN(std::vector<TimedPose> back, reader->ReadGroundTruthTrajectory());
  ASSERT_EQ(back.size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_EQ(back[i].timestamp_s, poses[i].timestamp_s);  // shortest exact decimal
    EXPECT_EQ(back[i].world_T_sensor.translation(), poses[i].world_T_sensor.translation());
    EXPECT_LT((back[i].world_T_sensor.linear() - poses[i].world_T_sensor.linear()).cwiseAbs().maxCoeff(), 1e-15);
  }
  ASSERT_OK_AND_ASSIGN(TriangleMesh m, reader->ReadGroundTruthMesh(1));
  ASSERT_EQ(m.num_vertices(), 3u);
  EXPECT_EQ(m.vertices[2], mesh.vertices[2]);
  const SequenceReader::CheckReport report = reader->Check({});
  EXPECT_TRUE(report.ok());
  EXPECT_EQ(report.gt_meshes, 2);
  EXPECT_TRUE(report.gt_trajectory);
}

void Replace(const fs::path& path, const std::string& from, const std::string& to) {
  std::string text = testing::ReadFile(path);
  const size_t at = text.find(from);
  ASSERT_NE(at, std::string::npos) << from;
  text.replace(at, from.size(), to);
  testing::WriteFile(path, text);
}

TEST(SequenceTest, FramesCsvBadRowNamesFileLineAndColumn) {
  testing::ScratchDir dir;
  ASSERT_OK(WriteSmallSequence(dir.path()));
  const fs::path csv = dir / "frames.csv";
  // Line 3 is frame 1: "1,<t>,<stamp>," → make bar1's (dropped) cell non-numeric.
  std::string text = testing::ReadFile(csv);
  const size_t line3 = text.find('\n', text.find('\n') + 1) + 1;
  const size_t eol = text.find('\n', line3);
  text.replace(eol - 0, 0, "x");  // "…,"  → "…,x"
  testing::WriteFile(csv, text);
  const auto r = SequenceReader::Open(dir.path());
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(),
              HasSubstr("frames.csv:3: column 'bar1': expected an integer timestamp in ns (or an empty cell for a "
                        "dropped frame), got 'x'"));
  EXPECT_THAT(r.status().message(), HasSubstr(csv.string()));
}

TEST(SequenceTest, FramesCsvHeaderMustListTheRigSensors) {
  testing::ScratchDir dir;
  ASSERT_OK(WriteSmallSequence(dir.path()));
  Replace(dir / "frames.csv", "frame,time_ns,bar0,bar1", "frame,time_ns,bar0,bar9");
  const auto r = SequenceReader::Open(dir.path());
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("frames.csv:1: column 'bar9' is not a sensor of rig.yaml"));
}

TEST(SequenceTest, FrameCountMustMatchTheRows) {
  testing::ScratchDir dir;
  ASSERT_OK(WriteSmallSequence(dir.path()));
  Replace(dir / "sequence.yaml", "frame_count: 3", "frame_count: 4");
  const auto r = SequenceReader::Open(dir.path());
  ASSERT_FALSE(r.ok());
  EXPECT_THAT(r.status().message(), HasSubstr("frame_count is 4"));
  EXPECT_THAT(r.status().message(), HasSubstr("has 3 rows"));
}

TEST(SequenceTest, MissingSensorFolderIsNotFoundNamingIt) {
  testing::ScratchDir dir;
  ASSERT_OK(WriteSmallSequence(dir.path()));
  fs::remove_all(dir / "bar1");
  const auto r = SequenceReader::Open(dir.path());
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(r.status().message(), HasSubstr((dir / "bar1").string()));
  EXPECT_THAT(r.status().message(), HasSubstr("sensor 'bar1'"));
}

TEST(SequenceTest, RigWithMissingKeyNamesRigYamlAndKey) {
  testing::ScratchDir dir;
  ASSERT_OK(WriteSmallSequence(dir.path()));
  std::string rig = testing::ReadFile(dir / "rig.yaml");
  const size_t at = rig.find("      unit_m:");
  rig.erase(at, rig.find('\n', at) - at + 1);
  testing::WriteFile(dir / "rig.yaml", rig);
  const auto r = SequenceReader::Open(dir.path());
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(r.status().message(), HasSubstr((dir / "rig.yaml").string() + ":"));
  EXPECT_THAT(r.status().message(), HasSubstr("missing key 'sensors[0].depth.unit_m'"));
}

TEST(SequenceTest, TruncatedEightBitAndWrongSizeImagesNameTheFile) {
  testing::ScratchDir dir;
  ASSERT_OK(WriteSmallSequence(dir.path()));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SequenceReader> reader, SequenceReader::Open(dir.path()));
  const fs::path depth0 = reader->DepthPath(0, 0);
  const std::string good = testing::ReadFile(depth0);

  testing::WriteFile(depth0, good.substr(0, good.size() / 2));
  Result<FrameSet> r = reader->ReadFrameSet(0);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_THAT(r.status().message(), HasSubstr(depth0.string()));

  ASSERT_TRUE(cv::imwrite(depth0.string(), cv::Mat(24, 32, CV_8UC1, cv::Scalar(9))));
  r = reader->ReadFrameSet(0);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr(depth0.string()));
  EXPECT_THAT(r.status().message(), HasSubstr("16-bit"));

  ASSERT_TRUE(cv::imwrite(depth0.string(), cv::Mat(20, 30, CV_16UC1, cv::Scalar(900))));
  r = reader->ReadFrameSet(0);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr(depth0.string() + ": image is 30x20, but rig.yaml gives sensor 'bar0' "
                                              "depth size 32x24"));
  // Check() collects the same problem instead of stopping.
  const SequenceReader::CheckReport report = reader->Check({});
  EXPECT_FALSE(report.ok());
  ASSERT_FALSE(report.problems.empty());
  EXPECT_THAT(report.problems[0], HasSubstr(depth0.string()));
}

TEST(SequenceTest, CheckFindsMissingAndStrayImages) {
  testing::ScratchDir dir;
  ASSERT_OK(WriteSmallSequence(dir.path()));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SequenceReader> reader, SequenceReader::Open(dir.path()));
  fs::remove(reader->DepthPath(1, 2));
  fs::copy_file(reader->DepthPath(1, 0), reader->DepthPath(1, 1));  // frame 1 of bar1 was dropped
  const SequenceReader::CheckReport report = reader->Check({});
  EXPECT_EQ(report.missing_images, 1);
  EXPECT_EQ(report.stray_images, 1);
  ASSERT_EQ(report.problems.size(), 2u);
  EXPECT_THAT(report.problems[0], HasSubstr(reader->DepthPath(1, 1).string()));
  EXPECT_THAT(report.problems[1], HasSubstr(reader->DepthPath(1, 2).string()));
  EXPECT_EQ(reader->ReadFrameSet(2).status().code(), StatusCode::kNotFound);
}

TEST(SequenceTest, WriterRejectsWrongSizesUnitsAndOrder) {
  testing::ScratchDir dir;
  const calib::Rig rig = SmallRig();
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SequenceWriter> writer, SequenceWriter::Create(dir.path(), {}, rig));
  std::vector<FrameSet> sets = SmallFrameSets(rig);
  EXPECT_EQ(writer->WriteFrameSet(sets[1]).code(), StatusCode::kInvalidArgument);  // frame 0 first
  FrameSet bad = sets[0];
  bad.frames[0].depth.unit_m = 0.0002;
  EXPECT_THAT(writer->WriteFrameSet(bad).message(), HasSubstr("unit_m"));
  bad = sets[0];
  bad.frames[1].color = ColorImage(8, 8);
  EXPECT_THAT(writer->WriteFrameSet(bad).message(), HasSubstr("colour is 8x8, the rig says 40x30"));
  // A non-empty folder is refused without overwrite.
  EXPECT_EQ(SequenceWriter::Create(dir.path(), {}, rig).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::capture
