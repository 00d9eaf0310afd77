// Colour over USB: a usb: depth source with a usb: colour stream (its own scripted transport),
// YUYV 4:2:2 checked pixel by pixel against an independent BT.601 computation, MJPEG encoded here
// by cv::imencode and checked by PSNR after the source decodes it, broken colour frames dropped
// and counted, colour paired with depth by stamp, a colour stream removed and back while depth
// goes on.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "capture/source/usb_source.h"
#include "capture/source/uvc_format.h"
#include "scripted_usb_transport.h"
#include "support/test_env.h"

namespace holocap::capture {
namespace {

using Ms = std::chrono::milliseconds;

constexpr int kDw = 8, kDh = 6;

uint32_t Pts(int n) { return 1000 + 33333u * n; }

std::vector<uint8_t> DepthBytes(int n) {
  std::vector<uint8_t> b(kDw * kDh * 2);
  for (int i = 0; i < kDw * kDh; ++i) {
    const uint16_t v = static_cast<uint16_t>(1000 + n * 100 + i);
    std::memcpy(&b[2 * i], &v, 2);
  }
  return b;
}

calib::Sensor ColorSensor(int cw, int ch) {
  calib::Sensor s;
  s.id = "bar0";
  s.depth = CameraModel::Pinhole(kDw, kDh, 8, 8, 3.5, 2.5);
  s.color = CameraModel::Pinhole(cw, ch, 20, 20, cw / 2.0, ch / 2.0);
  return s;
}

// The colour stream on an isochronous endpoint 0x83 of the same device.
std::shared_ptr<UsbScript> ColorScript() {
  auto s = std::make_shared<UsbScript>();
  s->endpoint = 0x83;
  s->endpoint_info.type = UsbTransferType::kIsochronous;
  s->endpoint_info.interface_number = 2;
  s->endpoint_info.iso_alt_bytes = {{1, 1024}, {2, 3072}};
  return s;
}

// A colour frame as isochronous transfers of 4 packets, payloads of up to 200 data bytes.
void PushIsoColor(UsbScript* s, int fid, uint32_t pts, const std::vector<uint8_t>& bytes) {
  std::vector<UsbIsoPacket> packets;
  for (size_t from = 0; from < bytes.size(); from += 200) {
    const size_t len = std::min<size_t>(200, bytes.size() - from);
    packets.push_back({UsbIsoPacket::Status::kCompleted,
                       UvcPayload(fid, from + len == bytes.size(), pts, bytes.data() + from, len)});
  }
  for (size_t i = 0; i < packets.size(); i += 4) {
    UsbTransfer t;
    t.packets.assign(packets.begin() + i, packets.begin() + std::min(packets.size(), i + 4));
    s->transfers.push_back(std::move(t));
  }
}

struct ColorRig {
  std::shared_ptr<UsbScript> depth = std::make_shared<UsbScript>(), color = ColorScript();
  std::unique_ptr<UsbSource> src;
};

ColorRig MakeRig(int cw, int ch, const std::string& color_uri) {
  ColorRig r;
  SensorSourceSpec spec;
  spec.depth = *ParseSourceUri("usb:2bc5:0401:AY42?endpoint=130");
  spec.color = *ParseSourceUri(color_uri);
  auto src = UsbSource::Open(spec, ColorSensor(cw, ch), 0, std::make_unique<ScriptedUsbTransport>(r.depth),
                             std::make_unique<ScriptedUsbTransport>(r.color));
  EXPECT_TRUE(src.ok()) << src.status().message();
  if (src.ok()) r.src = std::move(*src);
  return r;
}

Frame ReadFrame(UsbSource* src) {
  for (int i = 0; i < 20; ++i) {
    Result<SourceRead> r = src->Read(Ms(2));
    EXPECT_TRUE(r.ok());
    if (r->outcome == ReadOutcome::kFrame) return std::move(r->frame);
  }
  ADD_FAILURE() << "no frame";
  return {};
}

// BT.601 with Y in 16..235 and chroma in 16..240, in double precision, rounded and clamped. Y
// below 16 (footroom) is black: OpenCV's COLOR_YUV2RGB_YUYV clips it there (without that, Y = 0
// with strong chroma differs by up to 18 levels in G).
Rgb8 Bt601(int y, int u, int v) {
  const double c = 1.164 * std::max(0, y - 16), d = u - 128.0, e = v - 128.0;
  auto q = [](double x) { return static_cast<uint8_t>(std::clamp(std::lround(x), 0l, 255l)); };
  return {q(c + 1.596 * e), q(c - 0.391 * d - 0.813 * e), q(c + 2.018 * d)};
}

TEST(UvcColorTest, YuyvFrameMatchesAnIndependentBt601Conversion) {
  constexpr int kCw = 16, kCh = 12;
  ColorRig rig = MakeRig(kCw, kCh, "usb:2bc5:0401:AY42?endpoint=131&format=yuyv");
  ASSERT_NE(rig.src, nullptr);
  // Every Y, U and V value somewhere (extremes included: clamping is exercised).
  std::mt19937 rng(7);
  std::vector<uint8_t> yuyv(kCw * kCh * 2);
  for (size_t i = 0; i < yuyv.size(); ++i) yuyv[i] = static_cast<uint8_t>(i < 256 ? i : rng() & 0xff);
  PushBulkFrame(rig.depth.get(), 0, Pts(0), DepthBytes(0));
  PushIsoColor(rig.color.get(), 0, Pts(0) + 2000, yuyv);  // 2 ms after the depth frame
  ASSERT_OK(rig.src->Start());
  const Frame f = ReadFrame(rig.src.get());
  ASSERT_EQ(f.color.width(), kCw);
  ASSERT_EQ(f.color.height(), kCh);
  int max_diff = 0;
  double sum_diff = 0;
  for (int y = 0; y < kCh; ++y)
    for (int x = 0; x < kCw; ++x) {
      const size_t pair = (static_cast<size_t>(y) * kCw + (x & ~1)) * 2;  // Y0 U Y1 V
      const Rgb8 want = Bt601(yuyv[pair + (x & 1 ? 2 : 0)], yuyv[pair + 1], yuyv[pair + 3]);
      const Rgb8 got = f.color.at(x, y);
      for (auto [a, b] : {std::pair{got.r, want.r}, std::pair{got.g, want.g}, std::pair{got.b, want.b}}) {
        max_diff = std::max(max_diff, std::abs(a - b));
        sum_diff += std::abs(a - b);
      }
    }
  std::printf("YUYV %dx%d vs BT.601: max |diff| %d, mean %.3f (8-bit levels)\n", kCw, kCh, max_diff,
              sum_diff / (kCw * kCh * 3));
  EXPECT_LE(max_diff, 1);  // OpenCV's fixed-point rounding against exact arithmetic
  const SourceHealth h = rig.src->health();
  EXPECT_EQ(h.counters.at("color_paired"), 1);
  EXPECT_EQ(h.counters.at("color_usb_isochronous"), 1);
  EXPECT_EQ(rig.color->last_config.interface_number, 2);
  EXPECT_EQ(rig.color->last_config.alt_setting, 1);  // 16x12x2 bytes at 30 fps fit 1024 per microframe
}

double Psnr(const cv::Mat& a, const cv::Mat& b) {
  double se = 0;
  for (int y = 0; y < a.rows; ++y)
    for (int x = 0; x < a.cols * 3; ++x) {
      const double d = double(a.ptr<uint8_t>(y)[x]) - double(b.ptr<uint8_t>(y)[x]);
      se += d * d;
    }
  const double mse = se / (a.rows * a.cols * 3);
  return 10 * std::log10(255.0 * 255.0 / std::max(mse, 1e-12));
}

TEST(UvcColorTest, MjpegFrameDecodesWithinAPsnrBoundAndBrokenOnesAreDropped) {
  constexpr int kCw = 64, kCh = 48;
  ColorRig rig = MakeRig(kCw, kCh, "usb:2bc5:0401:AY42?endpoint=131&format=mjpeg");
  ASSERT_NE(rig.src, nullptr);
  // A smooth RGB scene: gradients and a disc.
  cv::Mat rgb(kCh, kCw, CV_8UC3);
  for (int y = 0; y < kCh; ++y)
    for (int x = 0; x < kCw; ++x) rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(uchar(x * 4), uchar(y * 5), uchar(128 + x - y));
  cv::circle(rgb, {40, 20}, 10, cv::Scalar(250, 200, 30), cv::FILLED, cv::LINE_AA);
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uint8_t> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 90}));
  std::vector<uint8_t> padded = jpeg;
  padded.insert(padded.end(), 7, 0);  // devices may pad after the end marker
  const std::vector<uint8_t> cut(jpeg.begin(), jpeg.end() - 300);  // EOF came early
  for (int n = 0; n < 3; ++n) PushBulkFrame(rig.depth.get(), n % 2, Pts(n), DepthBytes(n));
  PushIsoColor(rig.color.get(), 0, Pts(0), padded);
  PushIsoColor(rig.color.get(), 1, Pts(1), cut);
  PushIsoColor(rig.color.get(), 0, Pts(2), jpeg);
  ASSERT_OK(rig.src->Start());
  Frame f = ReadFrame(rig.src.get());
  ASSERT_EQ(f.color.width(), kCw);
  const cv::Mat got(kCh, kCw, CV_8UC3, f.color.data());
  const double psnr = Psnr(rgb, got);
  std::printf("MJPEG %dx%d q90 (%zu bytes): PSNR %.2f dB after decode\n", kCw, kCh, jpeg.size(), psnr);
  EXPECT_GT(psnr, 30.0);
  f = ReadFrame(rig.src.get());  // its JPEG has no end: no colour, the depth frame still comes
  EXPECT_EQ(f.color.width(), 0);
  EXPECT_EQ(f.stamp_ns, int64_t{Pts(1)} * 1000);
  f = ReadFrame(rig.src.get());
  ASSERT_EQ(f.color.width(), kCw);
  EXPECT_NEAR(Psnr(rgb, cv::Mat(kCh, kCw, CV_8UC3, f.color.data())), psnr, 1e-9);
  const SourceHealth h = rig.src->health();
  EXPECT_EQ(h.frames, 3);
  EXPECT_EQ(h.counters.at("color_paired"), 2);
  EXPECT_EQ(h.counters.at("color_decode_errors"), 1);
  // The decoder's own checks.
  ColorImage img;
  EXPECT_EQ(DecodeUvcColor(UvcFormat::kMjpeg, cut, kCw, kCh, &img).code(), StatusCode::kDataLoss);
  EXPECT_EQ(DecodeUvcColor(UvcFormat::kMjpeg, jpeg, kCw * 2, kCh, &img).code(), StatusCode::kDataLoss);
  EXPECT_EQ(DecodeUvcColor(UvcFormat::kYuyv, jpeg, kCw, kCh, &img).code(), StatusCode::kDataLoss);
}

TEST(UvcColorTest, ColourPairsWithTheNearestDepthFrameAndBrokenColourIsCounted) {
  constexpr int kCw = 16, kCh = 12;
  ColorRig rig = MakeRig(kCw, kCh, "usb:2bc5:0401:AY42?endpoint=131");  // yuyv by default
  ASSERT_NE(rig.src, nullptr);
  std::vector<uint8_t> grey(kCw * kCh * 2);
  for (size_t i = 0; i < grey.size(); ++i) grey[i] = i % 2 ? 128 : 126;  // Y 126, U = V = 128
  for (int n = 0; n < 4; ++n) PushBulkFrame(rig.depth.get(), n % 2, Pts(n), DepthBytes(n));
  PushIsoColor(rig.color.get(), 0, Pts(0) - 40000, grey);  // older than any depth frame's window
  PushIsoColor(rig.color.get(), 1, Pts(0) + 30000, grey);  // 30 ms after frame 0: frame 1's (3.3 ms)
  // Frame 2's colour comes short (EOF after half of it): dropped, and frame 2 has none.
  PushIsoColor(rig.color.get(), 0, Pts(2), std::vector<uint8_t>(grey.begin(), grey.begin() + grey.size() / 2));
  PushIsoColor(rig.color.get(), 1, Pts(3) + 1000, grey);
  ASSERT_OK(rig.src->Start());
  std::vector<bool> coloured;
  for (int n = 0; n < 4; ++n) {
    const Frame f = ReadFrame(rig.src.get());
    EXPECT_EQ(f.stamp_ns, int64_t{Pts(n)} * 1000);
    coloured.push_back(f.color.width() == kCw);
    if (coloured.back()) {
      const Rgb8 want = Bt601(126, 128, 128);
      EXPECT_EQ(f.color.at(3, 4), want);
    }
  }
  EXPECT_EQ(coloured, (std::vector<bool>{false, true, false, true}));
  const SourceHealth h = rig.src->health();
  EXPECT_EQ(h.counters.at("color_paired"), 2);
  EXPECT_EQ(h.counters.at("color_unpaired"), 1);
  EXPECT_EQ(h.counters.at("color_uvc_dropped_short"), 1);
  EXPECT_EQ(h.counters.at("color_dropped"), 1);
  EXPECT_EQ(h.counters.count("color_decode_errors"), 0u);
}

TEST(UvcColorTest, ColourRemovalLeavesDepthStreamingAndReconnects) {
  constexpr int kCw = 16, kCh = 12;
  ColorRig rig = MakeRig(kCw, kCh, "usb:2bc5:0401:AY42?endpoint=131");
  ASSERT_NE(rig.src, nullptr);
  const std::vector<uint8_t> grey(kCw * kCh * 2, 128);
  for (int n = 0; n < 4; ++n) PushBulkFrame(rig.depth.get(), n % 2, Pts(n), DepthBytes(n));
  PushIsoColor(rig.color.get(), 0, Pts(0), grey);
  rig.color->transfers.push_back({UsbTransfer::Result::kNoDevice, {}, {}});  // then the colour stream is gone
  ASSERT_OK(rig.src->Start());
  EXPECT_EQ(ReadFrame(rig.src.get()).color.width(), kCw);
  rig.color->present = false;
  for (int n = 1; n <= 2; ++n) {
    const Frame f = ReadFrame(rig.src.get());
    EXPECT_EQ(f.stamp_ns, int64_t{Pts(n)} * 1000);  // depth goes on
    EXPECT_EQ(f.color.width(), 0);
  }
  EXPECT_EQ(rig.src->health().counters.at("color_connected"), 0);
  // Back (a hotplug arrival): colour again.
  rig.color->present = true;
  rig.color->hotplug.push_back({true, {0x2bc5, 0x0401, "", 1, 9}});
  PushIsoColor(rig.color.get(), 1, Pts(3), grey);
  const Frame f = ReadFrame(rig.src.get());
  EXPECT_EQ(f.stamp_ns, int64_t{Pts(3)} * 1000);
  EXPECT_EQ(f.color.width(), kCw);
  const SourceHealth h = rig.src->health();
  EXPECT_EQ(h.frames, 4);
  EXPECT_EQ(h.disconnects, 0);
  EXPECT_TRUE(h.connected);
  EXPECT_EQ(h.counters.at("color_disconnects"), 1);
  EXPECT_EQ(h.counters.at("color_reconnects"), 1);
  EXPECT_EQ(h.counters.at("color_connected"), 1);
  EXPECT_EQ(h.counters.at("color_paired"), 2);
  EXPECT_EQ(rig.color->opens, 2);
  EXPECT_EQ(rig.color->closes, 1);
}

TEST(UvcColorTest, ColourUriErrors) {
  for (const auto& [color, why] : std::vector<std::pair<std::string, std::string>>{
           {"usb:2bc5:0401?format=mono16", "colour streams take format=yuyv or mjpeg"},
           {"usb:2bc5:0401?format=rgb", "format 'rgb' is not one of"},
           {"aravis:cam", "must be a usb: URI too"}}) {
    SensorSourceSpec spec;
    spec.depth = *ParseSourceUri("usb:2bc5:0401");
    spec.color = *ParseSourceUri(color);
    auto script = std::make_shared<UsbScript>();
    const Status s = UsbSource::Open(spec, ColorSensor(16, 12), 0, std::make_unique<ScriptedUsbTransport>(script),
                                     std::make_unique<ScriptedUsbTransport>(script))
                         .status();
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << color;
    EXPECT_THAT(s.message(), ::testing::HasSubstr(why));
    EXPECT_THAT(s.message(), ::testing::HasSubstr(color));
  }
  // YUYV needs an even width.
  SensorSourceSpec spec;
  spec.depth = *ParseSourceUri("usb:2bc5:0401");
  spec.color = *ParseSourceUri("usb:2bc5:0401?endpoint=131");
  auto script = std::make_shared<UsbScript>();
  EXPECT_FALSE(UsbSource::Open(spec, ColorSensor(15, 12), 0, std::make_unique<ScriptedUsbTransport>(script),
                               std::make_unique<ScriptedUsbTransport>(script))
                   .ok());
}

}  // namespace
}  // namespace holocap::capture
