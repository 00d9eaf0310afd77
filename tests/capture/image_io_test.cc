#include "capture/image_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <random>

#include "support/test_env.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;

TEST(ImageIoTest, DepthColourAndMaskRoundTripExactly) {
  testing::ScratchDir dir;
  std::mt19937 prng(3);
  DepthImage depth;
  depth.counts = Image<uint16_t>(17, 9);
  for (uint16_t& c : depth.counts.pixels()) c = static_cast<uint16_t>(prng());
  ColorImage color(13, 7);
  for (Rgb8& c : color.pixels()) c = {uint8_t(prng()), uint8_t(prng()), uint8_t(prng())};
  Mask mask(17, 9);
  for (uint8_t& m : mask.pixels()) m = static_cast<uint8_t>(prng());
  ASSERT_OK(WriteDepthPng(depth, dir / "d.png"));
  ASSERT_OK(WriteColorImage(color, dir / "c.png"));
  ASSERT_OK(WriteMaskPng(mask, dir / "m.png"));
  ASSERT_OK_AND_ASSIGN(DepthImage d2, ReadDepthPng(dir / "d.png", 0.0002));
  ASSERT_OK_AND_ASSIGN(ColorImage c2, ReadColorImage(dir / "c.png"));
  ASSERT_OK_AND_ASSIGN(Mask m2, ReadMaskPng(dir / "m.png"));
  EXPECT_EQ(d2.unit_m, 0.0002);
  EXPECT_EQ(d2.counts.pixels(), depth.counts.pixels());
  EXPECT_EQ(c2.width(), 13);
  EXPECT_TRUE(c2.pixels() == color.pixels());
  EXPECT_EQ(m2.pixels(), mask.pixels());
}

TEST(ImageIoTest, ColourIsRgbInMemoryAndBgrForOpenCv) {
  testing::ScratchDir dir;
  ColorImage color(2, 1);
  color.at(0, 0) = {255, 0, 0};  // red
  color.at(1, 0) = {0, 0, 255};  // blue
  ASSERT_OK(WriteColorImage(color, dir / "c.png"));
  const cv::Mat bgr = cv::imread((dir / "c.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(bgr.type(), CV_8UC3);
  EXPECT_EQ(bgr.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 255));
  EXPECT_EQ(bgr.at<cv::Vec3b>(0, 1), cv::Vec3b(255, 0, 0));
  cv::Mat green(1, 1, CV_8UC3, cv::Scalar(10, 200, 30));  // B G R
  ASSERT_TRUE(cv::imwrite((dir / "g.jpg").string(), green, {cv::IMWRITE_JPEG_QUALITY, 100}));
  ASSERT_OK_AND_ASSIGN(ColorImage g, ReadColorImage(dir / "g.jpg"));
  EXPECT_NEAR(g.at(0, 0).r, 30, 3);
  EXPECT_NEAR(g.at(0, 0).g, 200, 3);
  EXPECT_NEAR(g.at(0, 0).b, 10, 3);
}

TEST(ImageIoTest, TruncatedPngIsDataLossNamingTheFile) {
  testing::ScratchDir dir;
  DepthImage depth;
  depth.counts = Image<uint16_t>(64, 48);
  std::mt19937 prng(1);
  for (uint16_t& c : depth.counts.pixels()) c = static_cast<uint16_t>(prng());
  const auto path = dir / "cut.png";
  ASSERT_OK(WriteDepthPng(depth, path));
  const std::string bytes = testing::ReadFile(path);
  testing::WriteFile(path, bytes.substr(0, bytes.size() / 2));
  const Result<DepthImage> r = ReadDepthPng(path, 0.001);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_THAT(r.status().message(), HasSubstr(path.string()));
  EXPECT_THAT(r.status().message(), HasSubstr("truncated"));
  // Cut just before the end too: only the IEND chunk is missing.
  testing::WriteFile(path, bytes.substr(0, bytes.size() - 6));
  EXPECT_EQ(ReadDepthPng(path, 0.001).status().code(), StatusCode::kDataLoss);
}

TEST(ImageIoTest, EightBitPngWhereDepthIsExpectedIsInvalidArgument) {
  testing::ScratchDir dir;
  const auto path = dir / "grey8.png";
  ASSERT_TRUE(cv::imwrite(path.string(), cv::Mat(4, 4, CV_8UC1, cv::Scalar(7))));
  const Result<DepthImage> r = ReadDepthPng(path, 0.001);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(r.status().message(), HasSubstr(path.string()));
  EXPECT_THAT(r.status().message(), HasSubstr("expected a 16-bit single-channel depth PNG, got a 8-bit 1-channel"));
  const Result<ColorImage> c = ReadColorImage(path);
  EXPECT_EQ(c.status().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(c.status().message(), HasSubstr("3-channel"));
}

TEST(ImageIoTest, MissingFileAndFailedWriteNameTheFile) {
  testing::ScratchDir dir;
  const Result<Mask> r = ReadMaskPng(dir / "nope.png");
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(r.status().message(), HasSubstr((dir / "nope.png").string()));
  Mask mask(2, 2, 1);
  const Status w = WriteMaskPng(mask, dir / "no-such-folder" / "m.png");
  EXPECT_EQ(w.code(), StatusCode::kDataLoss);
  EXPECT_THAT(w.message(), HasSubstr("no-such-folder"));
}

}  // namespace
}  // namespace holocap::capture
