#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <set>
#include <tuple>

#include "capture/image_io.h"
#include "capture/import/seven_scenes_importer.h"
#include "capture/import/tum_importer.h"
#include "capture/sequence.h"
#include "support/test_env.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

Eigen::Matrix4d ReadMatrix(const fs::path& path) {
  std::ifstream in(path);
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) in >> m(r, c);
  return m;
}

TEST(SevenScenesImportTest, ImportsRedKitchenFramesDepthAndPoses) {
  const fs::path src = testing::SharedDataDir() / "7scenes-redkitchen";
  ASSERT_TRUE(fs::exists(src / "frames" / "frame-000000.depth.png")) << src;
  testing::ScratchDir out;
  const auto start = std::chrono::steady_clock::now();
  // 600 frames take about 10-20 s on two shared cores; the unit test imports the first 120 (the
  // full import is checked with `holocap sequence import` + `check`, see docs/sequence-format.md).
  constexpr int kFrames = 120;
  ASSERT_OK_AND_ASSIGN(ImportSummary summary,
                       ImportSevenScenes({.in_dir = src, .out_dir = out / "seq", .max_frames = kFrames}));
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("7-Scenes import of %lld frames: %.1f s\n", static_cast<long long>(summary.frames_written), seconds);
  EXPECT_EQ(summary.source_frames, 600);
  EXPECT_EQ(summary.frames_written, kFrames);

  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SequenceReader> reader, SequenceReader::Open(out / "seq"));
  EXPECT_EQ(reader->info().frame_count, kFrames);
  EXPECT_EQ(reader->info().fps, 30.0);
  const calib::Sensor& sensor = reader->rig().sensors.at(0);
  EXPECT_EQ(sensor.depth.fx, 585.0);
  EXPECT_EQ(sensor.depth.cx, 320.0);
  EXPECT_EQ(sensor.depth_unit_m, 0.001);

  // Depth of frame 0 against the source PNG decoded independently by OpenCV, with 65535 → 0.
  const cv::Mat source = cv::imread((src / "frames" / "frame-000000.depth.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(source.type(), CV_16UC1);
  ASSERT_OK_AND_ASSIGN(FrameSet set, reader->ReadFrameSet(0));
  ASSERT_EQ(set.frames.size(), 1u);
  const DepthImage& depth = set.frames[0].depth;
  ASSERT_EQ(depth.width(), source.cols);
  ASSERT_EQ(depth.height(), source.rows);
  int64_t mismatches = 0;
  for (int y = 0; y < source.rows; ++y)
    for (int x = 0; x < source.cols; ++x) {
      const uint16_t s = source.at<uint16_t>(y, x);
      mismatches += depth.counts.at(x, y) != (s == 65535 ? 0 : s);
    }
  EXPECT_EQ(mismatches, 0);
  EXPECT_EQ(set.frames[0].color.width(), 640);

  // Trajectory: one pose per frame; pose 0 is frame-000000.pose.txt (its rotation is projected onto
  // SO(3), so it can differ from the file by the file's own orthonormality error and no more).
  ASSERT_OK_AND_ASSIGN(std::vector<TimedPose> poses, reader->ReadGroundTruthTrajectory());
  ASSERT_EQ(poses.size(), static_cast<size_t>(kFrames));
  EXPECT_DOUBLE_EQ(poses[kFrames - 1].timestamp_s, (kFrames - 1) / 30.0);
  for (int f : {0, kFrames - 1}) {
    const Eigen::Matrix4d m = ReadMatrix(src / "frames" / fmt::format("frame-{:06d}.pose.txt", f));
    const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
    const double ortho_error = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    EXPECT_LT((poses[f].world_T_sensor.translation() - m.topRightCorner<3, 1>()).cwiseAbs().maxCoeff(), 1e-9);
    EXPECT_LE((poses[f].world_T_sensor.linear() - r).cwiseAbs().maxCoeff(), ortho_error + 1e-9) << "frame " << f;
    if (f == 0) {
      EXPECT_LE((sensor.world_T_depth.matrix() - m).cwiseAbs().maxCoeff(), ortho_error + 1e-9);
    }
    std::printf("frame %d: rotation differs from pose.txt by %.3g (orthonormality error of the file %.3g)\n", f,
                (poses[f].world_T_sensor.linear() - r).cwiseAbs().maxCoeff(), ortho_error);
  }
  const SequenceReader::CheckReport report = reader->Check({});
  EXPECT_TRUE(report.ok()) << (report.problems.empty() ? "" : report.problems[0]);
  EXPECT_EQ(report.color_images, kFrames);
}

TEST(SevenScenesImportTest, MissingFolderIsNotFound) {
  testing::ScratchDir out;
  const auto r = ImportSevenScenes({.in_dir = out / "nothing", .out_dir = out / "seq"});
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(r.status().message(), HasSubstr("nothing"));
}

// associate.py's algorithm written out the slow way: all pairs, closest first.
std::vector<std::pair<size_t, size_t>> ReferenceAssociate(const std::vector<int64_t>& a, const std::vector<int64_t>& b,
                                                          int64_t max_diff) {
  std::vector<std::tuple<int64_t, size_t, size_t>> all;
  for (size_t i = 0; i < a.size(); ++i)
    for (size_t j = 0; j < b.size(); ++j)
      if (std::llabs(a[i] - b[j]) < max_diff) all.emplace_back(std::llabs(a[i] - b[j]), i, j);
  std::sort(all.begin(), all.end());
  std::vector<std::pair<size_t, size_t>> out;
  std::set<size_t> ua, ub;
  for (auto [d, i, j] : all)
    if (!ua.count(i) && !ub.count(j)) {
      ua.insert(i);
      ub.insert(j);
      out.emplace_back(i, j);
    }
  std::sort(out.begin(), out.end());
  return out;
}

TEST(TumImportTest, AssociationMatchesTheAllPairsReference) {
  std::mt19937 prng(42);
  for (int trial = 0; trial < 20; ++trial) {
    std::uniform_int_distribution<int64_t> jitter(-15'000'000, 15'000'000);
    std::vector<int64_t> a, b;
    for (int i = 0; i < 60; ++i) a.push_back(i * 33'000'000 + jitter(prng));
    for (int i = 0; i < 50; ++i) b.push_back(i * 40'000'000 + jitter(prng));
    std::sort(a.begin(), a.end());
    std::sort(b.begin(), b.end());
    EXPECT_EQ(internal::AssociateNearest(a, b, 20'000'000), ReferenceAssociate(a, b, 20'000'000)) << trial;
  }
  int64_t ns = 0;
  ASSERT_TRUE(internal::ParseTimestampNs("1305031102.175304", &ns));
  EXPECT_EQ(ns, 1305031102175304000);
  EXPECT_FALSE(internal::ParseTimestampNs("1305031102.17x", &ns));
}

TEST(TumImportTest, ImportsSyntheticTumFolderWithNearestAssociationAndScale) {
  testing::ScratchDir dir;
  const fs::path tum = dir / "rgbd_dataset_freiburg1_test";
  fs::create_directories(tum / "rgb");
  fs::create_directories(tum / "depth");
  // Depth at 0, 33, 66, 100 ms; colour at 5, 30, 38, 71, 150 ms. Nearest pairs: (0,5), (33,30),
  // (66,71); 100 has nothing within 20 ms; the 38 ms colour loses to 30 ms (3 ms vs 5 ms).
  const std::vector<std::string> depth_stamps = {"100.000000", "100.033000", "100.066000", "100.100000"};
  const std::vector<std::string> rgb_stamps = {"100.005000", "100.030000", "100.038000", "100.071000", "100.150000"};
  std::string depth_txt = "# depth maps\n# file: 'test.bag'\n# timestamp filename\n";
  for (size_t i = 0; i < depth_stamps.size(); ++i) {
    cv::Mat d(6, 8, CV_16UC1, cv::Scalar(0));
    d.at<uint16_t>(2, 3) = 5000;  // exactly 1.000 m at 5000 counts per metre
    d.at<uint16_t>(0, 0) = static_cast<uint16_t>(1000 + i);
    ASSERT_TRUE(cv::imwrite((tum / "depth" / (depth_stamps[i] + ".png")).string(), d));
    depth_txt += depth_stamps[i] + " depth/" + depth_stamps[i] + ".png\n";
  }
  std::string rgb_txt = "# color images\n";
  for (size_t i = 0; i < rgb_stamps.size(); ++i) {
    cv::Mat c(6, 8, CV_8UC3, cv::Scalar(0, 0, static_cast<double>(10 * (i + 1))));  // red = 10 * (i + 1)
    ASSERT_TRUE(cv::imwrite((tum / "rgb" / (rgb_stamps[i] + ".png")).string(), c));
    rgb_txt += rgb_stamps[i] + " rgb/" + rgb_stamps[i] + ".png\n";
  }
  testing::WriteFile(tum / "depth.txt", depth_txt);
  testing::WriteFile(tum / "rgb.txt", rgb_txt);
  // Ground truth at 100 Hz, x = stamp in seconds − 100.
  std::string gt = "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n";
  for (int k = 0; k <= 12; ++k) gt += fmt::format("{:.4f} {:.4f} 1.5 -0.5 0 0 0.6 0.8\n", 100.0 + k * 0.01, k * 0.01);
  testing::WriteFile(tum / "groundtruth.txt", gt);

  TumImportOptions options;
  options.in_dir = tum;
  options.out_dir = dir / "seq";
  ASSERT_OK_AND_ASSIGN(ImportSummary summary, ImportTum(options));
  EXPECT_EQ(summary.source_frames, 4);
  EXPECT_EQ(summary.frames_written, 3);
  EXPECT_EQ(summary.skipped_unmatched, 1);
  EXPECT_EQ(summary.skipped_no_pose, 0);

  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SequenceReader> reader, SequenceReader::Open(dir / "seq"));
  EXPECT_EQ(reader->info().name, "rgbd_dataset_freiburg1_test");
  ASSERT_EQ(reader->info().frame_count, 3);
  EXPECT_EQ(reader->rig().sensors[0].depth_unit_m, 0.0002);
  const int expected_red[3] = {10, 20, 40};  // colour images 0, 1 and 3
  const int64_t expected_ns[3] = {100'000'000'000, 100'033'000'000, 100'066'000'000};
  for (int f = 0; f < 3; ++f) {
    ASSERT_OK_AND_ASSIGN(FrameSet set, reader->ReadFrameSet(f));
    ASSERT_EQ(set.frames.size(), 1u);
    const Frame& frame = set.frames[0];
    EXPECT_EQ(set.rig_time_ns, expected_ns[f]);
    EXPECT_EQ(frame.depth.counts.at(0, 0), 1000 + f);
    EXPECT_EQ(frame.depth.counts.at(3, 2), 5000);
    EXPECT_NEAR(frame.depth.DepthM(3, 2), 1.0, 1e-12);
    EXPECT_EQ(frame.color.at(0, 0).r, expected_red[f]) << "frame " << f;
    EXPECT_EQ(frame.color.at(0, 0).b, 0);
  }
  ASSERT_OK_AND_ASSIGN(std::vector<TimedPose> poses, reader->ReadGroundTruthTrajectory());
  ASSERT_EQ(poses.size(), 3u);
  const double expected_x[3] = {0.0, 0.03, 0.07};  // nearest GT stamps to 0, 33, 66 ms
  for (int f = 0; f < 3; ++f) {
    EXPECT_NEAR(poses[f].timestamp_s, expected_ns[f] / 1e9, 1e-9);
    EXPECT_NEAR(poses[f].world_T_sensor.translation().x(), expected_x[f], 1e-12);
    EXPECT_NEAR(Eigen::Quaterniond(poses[f].world_T_sensor.linear()).z(), 0.6, 1e-12);
  }
  EXPECT_NEAR(reader->rig().sensors[0].world_T_depth.translation().y(), 1.5, 1e-12);
}

TEST(TumImportTest, MalformedListNamesFileAndLine) {
  testing::ScratchDir dir;
  testing::WriteFile(dir / "depth.txt", "# x\n100.0 depth/a.png\nbroken\n");
  testing::WriteFile(dir / "rgb.txt", "100.0 rgb/a.png\n");
  TumImportOptions options;
  options.in_dir = dir.path();
  options.out_dir = dir / "seq";
  const auto r = ImportTum(options);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr((dir / "depth.txt").string() + ":3:"));
}

}  // namespace
}  // namespace holocap::capture
