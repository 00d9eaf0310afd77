// UVC probe/commit (uvc_probe_commit.h): the control block against bytes worked out by hand
// from the field offsets of UVC 1.5 Table 4-75, and the negotiation through a scripted device
// (scripted_usb_transport.h): the requests in order with their wValue/wIndex, a device that
// STALLs, a UVC 1.0 device that takes only 26 bytes, a device that changes the interval and
// the payload size (its values are used: alternate setting, counters), one that changes the
// frame index (an error naming both), a frame size too small for the rig, a reset that
// negotiates again, and the URI keys' validation. Built in capture_test and usb_asan_test.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstring>

#include "capture/source/usb_source.h"
#include "capture/source/uvc_probe_commit.h"
#include "scripted_usb_transport.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
using Ms = std::chrono::milliseconds;

constexpr int kW = 8, kH = 6;
constexpr size_t kFrameBytes = kW * kH * 2;

// Every field distinct, and the 48 bytes they make, offset by offset (little-endian).
UvcProbeControl KnownControl() {
  UvcProbeControl c;
  c.hint = 0x0001;
  c.format_index = 2;
  c.frame_index = 3;
  c.frame_interval = 333333;  // 0x00051615
  c.key_frame_rate = 0x0102;
  c.p_frame_rate = 0x0304;
  c.comp_quality = 0x0506;
  c.comp_window_size = 0x0708;
  c.delay = 0x090a;
  c.max_video_frame_size = 614400;     // 0x00096000
  c.max_payload_transfer_size = 3072;  // 0x00000c00
  c.clock_frequency = 48000000;        // 0x02dc6c00
  c.framing_info = 0x03;
  c.preferred_version = 1;
  c.min_version = 1;
  c.max_version = 2;
  c.usage = 0x11;
  c.bit_depth_luma = 8;
  c.settings = 0x22;
  c.max_ref_frames_plus1 = 0x33;
  c.rate_control_modes = 0x4455;
  c.layout_per_stream = 0x0102030405060708ull;
  c.length = 48;
  return c;
}

const std::vector<uint8_t> kKnownBytes = {
    0x01, 0x00,              // 0  bmHint
    0x02,                    // 2  bFormatIndex
    0x03,                    // 3  bFrameIndex
    0x15, 0x16, 0x05, 0x00,  // 4  dwFrameInterval 333333
    0x02, 0x01,              // 8  wKeyFrameRate
    0x04, 0x03,              // 10 wPFrameRate
    0x06, 0x05,              // 12 wCompQuality
    0x08, 0x07,              // 14 wCompWindowSize
    0x0a, 0x09,              // 16 wDelay
    0x00, 0x60, 0x09, 0x00,  // 18 dwMaxVideoFrameSize 614400
    0x00, 0x0c, 0x00, 0x00,  // 22 dwMaxPayloadTransferSize 3072
    0x00, 0x6c, 0xdc, 0x02,  // 26 dwClockFrequency 48 MHz
    0x03,                    // 30 bmFramingInfo
    0x01, 0x01, 0x02,        // 31 bPreferedVersion, bMinVersion, bMaxVersion
    0x11, 0x08, 0x22, 0x33,  // 34 bUsage, bBitDepthLuma, bmSettings, bMaxNumberOfRefFramesPlus1
    0x55, 0x44,              // 38 bmRateControlModes
    0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01,  // 40 bmLayoutPerStream
};

TEST(UvcProbeCommitTest, PacksAndUnpacksTheSpecLayoutExactly) {
  ASSERT_EQ(kKnownBytes.size(), 48u);
  EXPECT_EQ(UvcProbeCommit::Pack(KnownControl()), kKnownBytes);
  auto c = UvcProbeCommit::Unpack(kKnownBytes);
  ASSERT_TRUE(c.ok()) << c.status().message();
  EXPECT_EQ(c->length, 48u);
  EXPECT_EQ(c->frame_interval, 333333u);
  EXPECT_EQ(c->max_video_frame_size, 614400u);
  EXPECT_EQ(c->max_payload_transfer_size, 3072u);
  EXPECT_EQ(c->clock_frequency, 48000000u);
  EXPECT_EQ(c->rate_control_modes, 0x4455);
  EXPECT_EQ(c->layout_per_stream, 0x0102030405060708ull);
  EXPECT_EQ(UvcProbeCommit::Pack(*c), kKnownBytes);  // round trip
  // UVC 1.1 and 1.0 blocks: the first 34 / 26 bytes; the later fields stay 0.
  for (size_t len : {34u, 26u}) {
    UvcProbeControl k = KnownControl();
    k.length = len;
    const std::vector<uint8_t> b = UvcProbeCommit::Pack(k);
    EXPECT_EQ(b, std::vector<uint8_t>(kKnownBytes.begin(), kKnownBytes.begin() + len));
    auto u = UvcProbeCommit::Unpack(b);
    ASSERT_TRUE(u.ok());
    EXPECT_EQ(u->length, len);
    EXPECT_EQ(u->max_payload_transfer_size, 3072u);
    EXPECT_EQ(u->usage, 0);
    EXPECT_EQ(u->clock_frequency, len == 34 ? 48000000u : 0u);
  }
  auto short_block = UvcProbeCommit::Unpack(std::vector<uint8_t>(kKnownBytes.begin(), kKnownBytes.begin() + 20));
  ASSERT_FALSE(short_block.ok());
  EXPECT_THAT(short_block.status().message(), HasSubstr("20 bytes"));
}

calib::Sensor UsbSensor() {
  calib::Sensor s;
  s.id = "bar0";
  s.depth = CameraModel::Pinhole(kW, kH, 8, 8, 3.5, 2.5);
  s.color = s.depth;
  return s;
}

std::shared_ptr<UsbScript> Script(int interface_number = 1) {
  auto s = std::make_shared<UsbScript>();
  s->endpoint = 0x82;
  s->endpoint_info.interface_number = interface_number;
  return s;
}

Result<std::unique_ptr<UsbSource>> Source(std::shared_ptr<UsbScript> s, const std::string& query) {
  auto uri = ParseSourceUri("usb:2bc5:0401:AY42?endpoint=130" + query);
  if (!uri.ok()) return uri.status();
  return UsbSource::Open(*uri, UsbSensor(), 0, std::make_unique<ScriptedUsbTransport>(std::move(s)));
}

std::vector<uint8_t> Frame(int n) {
  std::vector<uint8_t> b(kFrameBytes);
  for (size_t i = 0; i < b.size(); ++i) b[i] = static_cast<uint8_t>(n * 7 + i);
  return b;
}

TEST(UvcProbeCommitTest, SetsProbeGetsProbeCommitsInOrderThenStreams) {
  auto s = Script(/*interface_number=*/1);
  PushBulkFrame(s.get(), 0, 1000, Frame(0));
  auto src = Source(s, "&format_index=2&frame_index=3&interval=666666");
  ASSERT_TRUE(src.ok()) << src.status().message();
  ASSERT_TRUE((*src)->Start().ok());
  ASSERT_EQ(s->controls.size(), 3u);
  const auto& set = s->controls[0], &get = s->controls[1], &commit = s->controls[2];
  EXPECT_EQ(set.request.request_type, 0x21);
  EXPECT_EQ(set.request.request, UvcProbeCommit::kSetCur);
  EXPECT_EQ(set.request.value, 0x0100);  // VS_PROBE_CONTROL << 8
  EXPECT_EQ(set.request.index, 1);       // the VideoStreaming interface
  EXPECT_EQ(get.request.request_type, 0xa1);
  EXPECT_EQ(get.request.request, UvcProbeCommit::kGetCur);
  EXPECT_EQ(get.request.value, 0x0100);
  EXPECT_EQ(get.request.index, 1);
  EXPECT_EQ(commit.request.request_type, 0x21);
  EXPECT_EQ(commit.request.request, UvcProbeCommit::kSetCur);
  EXPECT_EQ(commit.request.value, 0x0200);  // VS_COMMIT_CONTROL << 8
  EXPECT_EQ(commit.request.index, 1);
  ASSERT_EQ(set.data.size(), 48u);
  auto proposed = UvcProbeCommit::Unpack(set.data);
  ASSERT_TRUE(proposed.ok());
  EXPECT_EQ(proposed->hint, 1);
  EXPECT_EQ(proposed->format_index, 2);
  EXPECT_EQ(proposed->frame_index, 3);
  EXPECT_EQ(proposed->frame_interval, 666666u);
  EXPECT_EQ(commit.data, get.data);  // the device's answer is what gets committed
  EXPECT_EQ(s->streams, 1);          // streaming only after the commit
  auto r = (*src)->Read(Ms(200));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->outcome, ReadOutcome::kFrame);
  // Without a format_index the defaults: format 1, frame 1, 1e7 / fps.
  auto d = Script();
  auto dsrc = Source(d, "&fps=25");
  ASSERT_TRUE(dsrc.ok());
  ASSERT_TRUE((*dsrc)->Start().ok());
  ASSERT_EQ(d->controls.size(), 3u);
  auto p = UvcProbeCommit::Unpack(d->controls[0].data);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->format_index, 1);
  EXPECT_EQ(p->frame_index, 1);
  EXPECT_EQ(p->frame_interval, 400000u);
  // probe=0: no control transfer at all.
  auto n = Script();
  auto nsrc = Source(n, "&probe=0");
  ASSERT_TRUE(nsrc.ok());
  ASSERT_TRUE((*nsrc)->Start().ok());
  EXPECT_TRUE(n->controls.empty());
}

TEST(UvcProbeCommitTest, ADeviceThatStallsTheProbeFailsClearlyAndClosesTheDevice) {
  auto s = Script(2);
  s->on_control = [](const UsbControlRequest&, std::span<uint8_t>) -> Result<int> {
    return DeviceError("control request 0x01: STALL (the device refused the request)");
  };
  auto src = Source(s, "");
  ASSERT_TRUE(src.ok());
  const Status st = (*src)->Start();
  ASSERT_FALSE(st.ok());
  EXPECT_THAT(st.message(), HasSubstr("usb:2bc5:0401:AY42"));
  EXPECT_THAT(st.message(), HasSubstr("UVC probe of interface 2"));
  EXPECT_THAT(st.message(), HasSubstr("STALL"));
  EXPECT_THAT(st.message(), HasSubstr("format_index="));
  ASSERT_EQ(s->controls.size(), 3u);  // 48, 34, 26 bytes, each refused; no GET_CUR, no commit
  EXPECT_EQ(s->controls[0].data.size(), 48u);
  EXPECT_EQ(s->controls[1].data.size(), 34u);
  EXPECT_EQ(s->controls[2].data.size(), 26u);
  EXPECT_EQ(s->streams, 0);
  EXPECT_EQ(s->opens, 1);
  EXPECT_EQ(s->closes, 1);
  EXPECT_FALSE(s->open);
  // With probe_len= only that length is tried.
  auto one = Script(2);
  one->on_control = s->on_control;
  auto src1 = Source(one, "&probe_len=34");
  ASSERT_TRUE(src1.ok());
  EXPECT_FALSE((*src1)->Start().ok());
  EXPECT_EQ(one->controls.size(), 1u);
}

TEST(UvcProbeCommitTest, AUvc10DeviceNegotiatesWith26Bytes) {
  auto s = Script();
  std::vector<uint8_t> state;
  s->on_control = [&state](const UsbControlRequest& q, std::span<uint8_t> data) -> Result<int> {
    if (data.size() != 26) return DeviceError("STALL");
    if ((q.request_type & 0x80) == 0) {
      state.assign(data.begin(), data.end());
    } else {
      std::copy(state.begin(), state.end(), data.begin());
    }
    return 26;
  };
  auto src = Source(s, "");
  ASSERT_TRUE(src.ok());
  ASSERT_TRUE((*src)->Start().ok());
  ASSERT_EQ(s->controls.size(), 5u);  // SET 48 (stall), SET 34 (stall), SET 26, GET 26, COMMIT 26
  EXPECT_EQ(s->controls[2].data.size(), 26u);
  EXPECT_EQ(s->controls[3].data.size(), 26u);
  EXPECT_EQ(s->controls[4].request.value, 0x0200);
  EXPECT_EQ(s->controls[4].data.size(), 26u);
  EXPECT_EQ((*src)->health().counters.at("uvc_probe_len"), 26);
}

// A device that answers with its own interval and sizes: the proposal, with those replaced.
std::function<Result<int>(const UsbControlRequest&, std::span<uint8_t>)> Answering(uint32_t interval,
                                                                                   uint32_t frame_bytes,
                                                                                   uint32_t payload_bytes,
                                                                                   int frame_index = 0) {
  auto state = std::make_shared<std::vector<uint8_t>>();
  return [=](const UsbControlRequest& q, std::span<uint8_t> data) -> Result<int> {
    if ((q.request_type & 0x80) == 0) {
      state->assign(data.begin(), data.end());
      return static_cast<int>(data.size());
    }
    auto c = UvcProbeCommit::Unpack(*state);
    if (!c.ok()) return c.status();
    c->frame_interval = interval;
    c->max_video_frame_size = frame_bytes;
    c->max_payload_transfer_size = payload_bytes;
    if (frame_index > 0) c->frame_index = static_cast<uint8_t>(frame_index);
    const std::vector<uint8_t> b = UvcProbeCommit::Pack(*c);
    std::copy(b.begin(), b.end(), data.begin());
    return static_cast<int>(b.size());
  };
}

TEST(UvcProbeCommitTest, TheDevicesIntervalAndPayloadSizeAreUsed) {
  auto s = Script(1);
  s->endpoint_info.type = UsbTransferType::kIsochronous;
  s->endpoint_info.iso_alt_bytes = {{1, 128}, {2, 1024}, {3, 3072}};
  s->endpoint_info.intervals_per_second = 8000;
  // 8x6 Mono16 at 30 fps needs ceil(96·30/8000) + 12 = 13 bytes per microframe: alt 1 by the
  // bandwidth. The device asks for 900-byte payloads and a 400000 × 100 ns interval instead.
  s->on_control = Answering(400000, kFrameBytes, 900);
  auto src = Source(s, "");
  ASSERT_TRUE(src.ok());
  ASSERT_TRUE((*src)->Start().ok());
  EXPECT_EQ(s->last_config.alt_setting, 2);  // the smallest whose packets carry 900 bytes
  EXPECT_EQ(s->last_config.packet_bytes, 1024);
  ASSERT_EQ(s->controls.size(), 3u);
  auto committed = UvcProbeCommit::Unpack(s->controls[2].data);
  ASSERT_TRUE(committed.ok());
  EXPECT_EQ(committed->frame_interval, 400000u);
  EXPECT_EQ(committed->max_payload_transfer_size, 900u);
  const auto counters = (*src)->health().counters;
  EXPECT_EQ(counters.at("uvc_frame_interval_100ns"), 400000);
  EXPECT_EQ(counters.at("uvc_max_payload_bytes"), 900);
  EXPECT_EQ(counters.at("usb_alt_setting"), 2);
  // The same device without negotiation: the bandwidth's alt 1.
  auto p = Script(1);
  p->endpoint_info = s->endpoint_info;
  auto psrc = Source(p, "&probe=0");
  ASSERT_TRUE(psrc.ok());
  ASSERT_TRUE((*psrc)->Start().ok());
  EXPECT_EQ(p->last_config.alt_setting, 1);
  // Bulk: a read holds a whole negotiated payload.
  auto b = Script(1);
  b->on_control = Answering(333333, kFrameBytes, 65536);
  auto bsrc = Source(b, "");
  ASSERT_TRUE(bsrc.ok());
  ASSERT_TRUE((*bsrc)->Start().ok());
  EXPECT_EQ(b->last_config.max_payload, 65536u);
}

TEST(UvcProbeCommitTest, AChangedFrameIndexOrATooSmallFrameIsAnError) {
  auto s = Script(1);
  s->on_control = Answering(333333, kFrameBytes, 900, /*frame_index=*/1);
  auto src = Source(s, "&format_index=2&frame_index=3");
  ASSERT_TRUE(src.ok());
  const Status st = (*src)->Start();
  ASSERT_FALSE(st.ok());
  EXPECT_THAT(st.message(), HasSubstr("asked for format 2 frame 3"));
  EXPECT_THAT(st.message(), HasSubstr("answered format 2 frame 1"));
  EXPECT_EQ(s->controls.size(), 2u);  // nothing committed
  EXPECT_EQ(s->streams, 0);
  EXPECT_FALSE(s->open);
  // dwMaxVideoFrameSize below 8x6 Mono16's 96 bytes: the frame index names another size.
  auto t = Script(1);
  t->on_control = Answering(333333, 64, 900);
  auto tsrc = Source(t, "");
  ASSERT_TRUE(tsrc.ok());
  const Status ts = (*tsrc)->Start();
  ASSERT_FALSE(ts.ok());
  EXPECT_THAT(ts.message(), HasSubstr("at most 64 bytes"));
  EXPECT_THAT(ts.message(), HasSubstr("frame_index="));
  EXPECT_FALSE(t->open);
}

TEST(UvcProbeCommitTest, AResetNegotiatesAgain) {
  auto s = Script(1);
  for (int i = 0; i < 3; ++i) s->transfers.push_back({UsbTransfer::Result::kError, {}, {}});
  PushBulkFrame(s.get(), 0, 1000, Frame(0));
  auto src = Source(s, "");
  ASSERT_TRUE(src.ok());
  ASSERT_TRUE((*src)->Start().ok());
  auto r = (*src)->Read(Ms(500));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->outcome, ReadOutcome::kFrame);
  EXPECT_EQ(s->resets, 1);
  ASSERT_EQ(s->controls.size(), 6u);
  EXPECT_EQ(s->controls[3].request.value, 0x0100);
  EXPECT_EQ(s->controls[5].request.value, 0x0200);
  EXPECT_EQ(s->streams, 2);
}

TEST(UvcProbeCommitTest, UriKeysAreValidatedNamingTheKey) {
  for (const auto& [query, key] : std::vector<std::pair<std::string, std::string>>{
           {"&format_index=0", "format_index=0"},
           {"&frame_index=300", "frame_index=300"},
           {"&interval=-5", "interval=-5"},
           {"&probe_len=30", "probe_len=30"},
           {"&clock_window=1", "clock_window=1"},
       }) {
    auto src = Source(Script(), query);
    ASSERT_FALSE(src.ok()) << query;
    EXPECT_THAT(src.status().message(), HasSubstr(key)) << query;
  }
}

}  // namespace
}  // namespace holocap::capture
