// usb: sources through a scripted UsbTransport: UVC-style payload assembly from bulk transfers
// and from isochronous packets (across packets and transfers), every way a frame breaks dropped
// whole and counted under its cause, removal during streaming, hotplug arrival and removal,
// transfer errors and device reset, bulk/iso and alternate-setting choice; and the real libusb
// transport as far as this machine allows (enumeration, a device that is not there). Built twice:
// in capture_test, and in usb_asan_test with the USB objects under -fsanitize=address (LSan on).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <deque>

#include "capture/source/source_factory.h"
#include "capture/source/usb_source.h"
#include "scripted_usb_transport.h"
#include "support/test_env.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
using Ms = std::chrono::milliseconds;

constexpr int kW = 8, kH = 6;
constexpr size_t kFrameBytes = kW * kH * 2;

// Frame `n`'s depth: counts n*100 + pixel index.
std::vector<uint8_t> FrameBytes(int n) {
  std::vector<uint8_t> b(kFrameBytes);
  for (int i = 0; i < kW * kH; ++i) {
    const uint16_t v = static_cast<uint16_t>(n * 100 + i);
    std::memcpy(&b[2 * i], &v, 2);
  }
  return b;
}

uint32_t Pts(int n) { return 1000 + 33333u * n; }

// Frame n in 3 bulk payloads with UVC headers (FID = n % 2, PTS = Pts(n), EOF on the last).
void PushFrame(UsbScript* s, int n, bool error_flag = false) {
  PushBulkFrame(s, n % 2, Pts(n), FrameBytes(n), 3, error_flag);
}

calib::Sensor UsbSensor() {
  calib::Sensor s;
  s.id = "bar0";
  s.depth = CameraModel::Pinhole(kW, kH, 8, 8, 3.5, 2.5);
  s.color = s.depth;
  return s;
}

std::unique_ptr<UsbSource> MakeSource(std::shared_ptr<UsbScript> script,
                                      const std::string& uri_text = "usb:2bc5:0401:AY42?endpoint=130") {
  auto uri = ParseSourceUri(uri_text);
  EXPECT_TRUE(uri.ok());
  auto src = UsbSource::Open(*uri, UsbSensor(), 0, std::make_unique<ScriptedUsbTransport>(script));
  EXPECT_TRUE(src.ok()) << src.status().message();
  return std::move(*src);
}

// Reads until a frame or `tries` non-frame outcomes; returns the outcomes seen.
std::vector<ReadOutcome> ReadUntilFrame(UsbSource* src, Frame* out, int tries = 20) {
  std::vector<ReadOutcome> seen;
  for (int i = 0; i < tries; ++i) {
    Result<SourceRead> r = src->Read(Ms(1));
    EXPECT_TRUE(r.ok());
    seen.push_back(r->outcome);
    if (r->outcome == ReadOutcome::kFrame) {
      *out = std::move(r->frame);
      break;
    }
  }
  return seen;
}

// Every frame the source delivers until it times out `idle` times in a row.
std::vector<Frame> ReadAll(UsbSource* src, int idle = 3) {
  std::vector<Frame> frames;
  for (int quiet = 0; quiet < idle;) {
    Result<SourceRead> r = src->Read(Ms(1));
    EXPECT_TRUE(r.ok());
    if (r->outcome == ReadOutcome::kFrame) {
      frames.push_back(std::move(r->frame));
      quiet = 0;
    } else {
      ++quiet;
    }
  }
  return frames;
}

// The frame number whose bytes `f` carries, or -1.
int FrameNumber(const Frame& f) {
  if (f.depth.width() != kW || f.depth.height() != kH) return -1;
  const int n = f.depth.counts.data()[0] / 100;
  std::vector<uint8_t> got(kFrameBytes);
  std::memcpy(got.data(), f.depth.counts.data(), got.size());
  return got == FrameBytes(n) && f.stamp_ns == int64_t{Pts(n)} * 1000 ? n : -1;
}

void ExpectFrame(const Frame& f, int n) {
  ASSERT_EQ(f.depth.width(), kW);
  std::vector<uint8_t> got(kW * kH * 2);
  std::memcpy(got.data(), f.depth.counts.data(), got.size());
  EXPECT_EQ(got, FrameBytes(n));
  EXPECT_EQ(f.stamp_ns, (1000 + 33333ll * n) * 1000);
}

TEST(UsbSourceTest, AssemblesUvcPayloadsIntoFrames) {
  auto script = std::make_shared<UsbScript>();
  for (int n = 0; n < 5; ++n) PushFrame(script.get(), n);
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  EXPECT_EQ(script->last_config.type, UsbTransferType::kBulk);  // the descriptor's type
  for (int n = 0; n < 5; ++n) {
    Frame f;
    ReadUntilFrame(src.get(), &f);
    ExpectFrame(f, n);
  }
  EXPECT_EQ(src->health().frames, 5);
  EXPECT_EQ(src->health().incomplete, 0);
  EXPECT_EQ(src->health().counters.at("usb_isochronous"), 0);
}

TEST(UsbSourceTest, RemovalDuringStreamingThenArrivalReconnects) {
  auto script = std::make_shared<UsbScript>();
  PushFrame(script.get(), 0);
  PushFrame(script.get(), 1);
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  Frame f;
  ReadUntilFrame(src.get(), &f);
  ExpectFrame(f, 0);
  // Pulled out after the first payload of frame 1.
  script->transfers.erase(script->transfers.begin() + 1, script->transfers.end());
  script->transfers.push_back({UsbTransfer::Result::kNoDevice, {}, {}});
  script->present = false;
  std::vector<ReadOutcome> seen = ReadUntilFrame(src.get(), &f, 5);
  EXPECT_THAT(seen, ::testing::Contains(ReadOutcome::kDisconnected));
  EXPECT_THAT(seen, ::testing::Not(::testing::Contains(ReadOutcome::kFrame)));
  EXPECT_FALSE(src->health().connected);
  // Plugged back in: arrival event, frames 2.. stream again; half frame 1 never delivered.
  script->present = true;
  script->hotplug.push_back({true, {0x2bc5, 0x0401, "", 1, 9}});
  PushFrame(script.get(), 2);
  seen = ReadUntilFrame(src.get(), &f);
  ASSERT_EQ(seen.back(), ReadOutcome::kFrame);
  ExpectFrame(f, 2);
  const SourceHealth h = src->health();
  EXPECT_EQ(h.disconnects, 1);
  EXPECT_EQ(h.reconnects, 1);
  EXPECT_TRUE(h.connected);
  EXPECT_EQ(h.frames, 2);
  EXPECT_EQ(script->opens, 2);
  EXPECT_EQ(script->closes, 1);
}

TEST(UsbSourceTest, HotplugRemovalEventClosesAndAnOtherDeviceIsIgnored) {
  auto script = std::make_shared<UsbScript>();
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  script->hotplug.push_back({false, {0x1234, 0x0001, "OTHER", 1, 2}});  // not ours
  Frame f;
  PushFrame(script.get(), 0);
  ReadUntilFrame(src.get(), &f);
  ExpectFrame(f, 0);
  // libusb's hotplug events carry no serial: the same model on another port is not ours, the
  // open device's bus and address are.
  script->hotplug.push_back({false, {0x2bc5, 0x0401, "", 1, 8}});
  ReadUntilFrame(src.get(), &f, 2);
  EXPECT_EQ(script->closes, 0);
  script->hotplug.push_back({false, {0x2bc5, 0x0401, "", 1, 7}});
  script->present = false;
  Result<SourceRead> r = src->Read(Ms(1));
  ASSERT_OK(r.status());
  EXPECT_EQ(r->outcome, ReadOutcome::kDisconnected);
  EXPECT_EQ(script->closes, 1);
  EXPECT_EQ(src->health().disconnects, 1);
}

TEST(UsbSourceTest, TransferErrorsResetTheDeviceAndBrokenFramesAreDropped) {
  auto script = std::make_shared<UsbScript>();
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  PushFrame(script.get(), 0, /*error_flag=*/true);  // ERR bit: dropped
  for (int i = 0; i < 3; ++i) script->transfers.push_back({UsbTransfer::Result::kError, {}, {}});
  script->transfers.push_back({UsbTransfer::Result::kCompleted, {1}, {}});  // bad header
  PushFrame(script.get(), 1);
  PushFrame(script.get(), 2);
  Frame f;
  ReadUntilFrame(src.get(), &f);
  // The bad header (a lost payload between frames) taints frame 1; frame 2 is whole.
  ExpectFrame(f, 2);
  SourceHealth h = src->health();
  EXPECT_EQ(script->resets, 1);
  EXPECT_EQ(script->streams, 2);  // restarted after the reset
  EXPECT_EQ(h.counters["usb_resets"], 1);
  EXPECT_EQ(h.counters["usb_transfer_errors"], 3);
  EXPECT_EQ(h.counters["usb_bad_headers"], 1);
  EXPECT_EQ(h.counters["uvc_dropped_err_bit"], 1);
  EXPECT_EQ(h.counters["uvc_dropped_bad_header"], 1);
  EXPECT_EQ(h.incomplete, 2);
  EXPECT_EQ(h.frames, 1);
  // A reset after which the device is gone is a removal.
  script->reset_fails = true;
  script->present = false;
  for (int i = 0; i < 3; ++i) script->transfers.push_back({UsbTransfer::Result::kError, {}, {}});
  std::vector<ReadOutcome> seen = ReadUntilFrame(src.get(), &f, 5);
  EXPECT_THAT(seen, ::testing::Contains(ReadOutcome::kDisconnected));
  EXPECT_EQ(src->health().disconnects, 1);
}

TEST(UsbSourceTest, UriErrorsNameTheUri) {
  auto script = std::make_shared<UsbScript>();
  for (const char* bad : {"usb:2bc5", "usb:xyz:0401", "usb:2bc5:0401?endpoint=1", "usb:2bc5:0401?transfer=int",
                          "usb:2bc5:0401?packets=0", "usb:2bc5:0401?format=yuyv", "usb:2bc5:0401?color=1"}) {
    auto uri = ParseSourceUri(bad);
    ASSERT_OK(uri.status());
    const Status s = UsbSource::Open(*uri, UsbSensor(), 0, std::make_unique<ScriptedUsbTransport>(script)).status();
    EXPECT_FALSE(s.ok()) << bad;
    EXPECT_THAT(s.message(), HasSubstr(bad));
  }
}

// ---- isochronous ----------------------------------------------------------------------------

UsbEndpointInfo IsoEndpoint(std::vector<std::pair<int, int>> alts, int intervals_per_second = 8000) {
  UsbEndpointInfo e;
  e.type = UsbTransferType::kIsochronous;
  e.interface_number = 1;
  e.iso_alt_bytes = std::move(alts);
  e.intervals_per_second = intervals_per_second;
  return e;
}

UsbIsoPacket Packet(std::vector<uint8_t> data) { return {UsbIsoPacket::Status::kCompleted, std::move(data)}; }
UsbIsoPacket ErrorPacket() { return {UsbIsoPacket::Status::kError, {}}; }

// Builds isochronous transfers of `per_transfer` packets from a stream of packets.
struct IsoStream {
  std::vector<UsbIsoPacket> packets;
  // Frame n's payloads of up to `chunk` data bytes each (the last with EOF), with a zero-length
  // packet after every payload when `gaps`.
  void Frame(int n, size_t chunk, bool gaps = false) {
    const std::vector<uint8_t> b = FrameBytes(n);
    for (size_t from = 0; from < b.size(); from += chunk) {
      const size_t len = std::min(chunk, b.size() - from);
      packets.push_back(Packet(UvcPayload(n % 2, from + len == b.size(), Pts(n), b.data() + from, len)));
      if (gaps) packets.push_back(Packet({}));
    }
  }
  void FlushTo(UsbScript* s, size_t per_transfer) {
    for (size_t i = 0; i < packets.size(); i += per_transfer) {
      UsbTransfer t;
      t.packets.assign(packets.begin() + i, packets.begin() + std::min(packets.size(), i + per_transfer));
      s->transfers.push_back(std::move(t));
    }
    packets.clear();
  }
};

std::shared_ptr<UsbScript> IsoScript() {
  auto s = std::make_shared<UsbScript>();
  s->endpoint_info = IsoEndpoint({{1, 128}, {2, 512}, {3, 1024}});
  return s;
}

TEST(UsbSourceIsoTest, AssemblesFramesAcrossPacketsAndTransfers) {
  auto script = IsoScript();
  IsoStream st;
  // 96-byte frames in 20-byte payloads (5 packets), with zero-length packets between them,
  // in transfers of 7 packets: frames straddle transfers and transfers hold parts of two frames.
  int zero_length = 0;
  for (int n = 0; n < 6; ++n) {
    st.Frame(n, 20, /*gaps=*/n % 2 == 1);
    if (n % 2 == 1) zero_length += 5;
  }
  // Header-only filler between frames, as devices send when idle (old FID after EOF: stale).
  st.packets.push_back(Packet(UvcPayload(1, false, Pts(5), nullptr, 0)));
  st.Frame(6, 33);
  const size_t packets = st.packets.size();
  st.FlushTo(script.get(), 7);
  const size_t transfers = script->transfers.size();
  auto src = MakeSource(script, "usb:2bc5:0401:AY42?endpoint=130&transfers=3&packets=7");
  ASSERT_OK(src->Start());
  const std::vector<Frame> frames = ReadAll(src.get());
  ASSERT_EQ(frames.size(), 7u);
  for (int n = 0; n < 7; ++n) EXPECT_EQ(FrameNumber(frames[n]), n);
  SourceHealth h = src->health();
  EXPECT_EQ(h.frames, 7);
  EXPECT_EQ(h.incomplete, 0);
  EXPECT_EQ(h.counters["usb_isochronous"], 1);
  EXPECT_EQ(h.counters["usb_iso_transfers"], static_cast<int64_t>(transfers));
  EXPECT_EQ(h.counters["uvc_empty_packets"], zero_length);
  EXPECT_EQ(h.counters["uvc_stale_payloads"], 0);  // the filler has no data
  EXPECT_EQ(transfers, 7u);  // 49 packets in 7s
  EXPECT_EQ(packets, 5u * 6 + 15 + 1 + 3);
  // What the transport was asked for: the URI's counts, the interface and the chosen alternate
  // setting's packet size.
  EXPECT_EQ(script->last_config.type, UsbTransferType::kIsochronous);
  EXPECT_EQ(script->last_config.interface_number, 1);
  EXPECT_EQ(script->last_config.transfers, 3);
  EXPECT_EQ(script->last_config.packets, 7);
  EXPECT_EQ(script->last_config.alt_setting, 1);
  EXPECT_EQ(script->last_config.packet_bytes, 128);
}

TEST(UsbSourceIsoTest, EveryBrokenFrameIsDroppedWholeAndCountedByCause) {
  auto script = IsoScript();
  IsoStream st;
  auto payload = [&](int n, size_t from, size_t len, bool eof, bool err = false) {
    const std::vector<uint8_t> fb = FrameBytes(n);
    return Packet(UvcPayload(n % 2, eof, Pts(n), fb.data() + from, len, err));
  };
  st.Frame(0, 32);  // whole
  // 1: an errored packet in the middle (its data never arrived).
  st.packets.push_back(payload(1, 0, 32, false));
  st.packets.push_back(ErrorPacket());
  st.packets.push_back(payload(1, 64, 32, true));
  st.Frame(2, 32);  // whole
  // 3: the ERR bit on its second payload.
  st.packets.push_back(payload(3, 0, 32, false));
  st.packets.push_back(payload(3, 32, 32, false, /*err=*/true));
  st.packets.push_back(payload(3, 64, 32, true));
  // 4: FID toggles mid-frame: two payloads, then frame 5 starts without an EOF.
  st.packets.push_back(payload(4, 0, 32, false));
  st.packets.push_back(payload(4, 32, 32, false));
  st.Frame(5, 32);  // whole (its start closed frame 4)
  // 6: short: EOF after 64 of 96 bytes.
  st.packets.push_back(payload(6, 0, 32, false));
  st.packets.push_back(payload(6, 32, 32, true));
  st.Frame(7, 32);  // whole
  // 8: a bad header in the middle.
  st.packets.push_back(payload(8, 0, 32, false));
  st.packets.push_back(Packet({1}));
  st.packets.push_back(payload(8, 32, 64, true));
  st.Frame(9, 48);  // whole
  // 10: overflow: 128 bytes before EOF.
  st.packets.push_back(payload(10, 0, 64, false));
  st.packets.push_back(payload(10, 0, 64, true));
  st.FlushTo(script.get(), 4);
  // 11: the consumer fell behind: transfers lost between the device and Next().
  UsbTransfer first;
  first.packets = {payload(11, 0, 32, false)};
  script->transfers.push_back(first);
  script->transfers.push_back({UsbTransfer::Result::kOverrun, {}, {}});
  UsbTransfer last;
  last.packets = {payload(11, 64, 32, true)};
  script->transfers.push_back(last);
  st.Frame(12, 96);  // whole
  st.FlushTo(script.get(), 4);

  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  std::vector<int> got;
  for (const Frame& f : ReadAll(src.get())) got.push_back(FrameNumber(f));
  EXPECT_EQ(got, (std::vector<int>{0, 2, 5, 7, 9, 12}));
  SourceHealth h = src->health();
  EXPECT_EQ(h.frames, 6);
  EXPECT_EQ(h.incomplete, 7);
  for (const char* cause : {"lost_packet", "err_bit", "fid_toggle", "short", "bad_header", "overflow", "overrun"})
    EXPECT_EQ(h.counters[std::string("uvc_dropped_") + cause], 1) << cause;
  EXPECT_EQ(h.counters["usb_iso_packet_errors"], 1);
  EXPECT_EQ(h.counters["uvc_err_payloads"], 1);
  EXPECT_EQ(h.counters["usb_bad_headers"], 1);
  EXPECT_EQ(h.counters["usb_overruns"], 1);
  EXPECT_EQ(h.counters["usb_resets"], 0);  // packet errors are not transfer errors
}

TEST(UsbSourceIsoTest, RemovalMidFrameThenArrivalAndReset) {
  auto script = IsoScript();
  IsoStream st;
  st.Frame(0, 40);
  st.Frame(1, 40);
  st.packets.pop_back();  // frame 1 has no end yet
  st.FlushTo(script.get(), 2);
  script->transfers.push_back({UsbTransfer::Result::kNoDevice, {}, {}});
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  Frame f;
  ReadUntilFrame(src.get(), &f);
  EXPECT_EQ(FrameNumber(f), 0);
  script->present = false;
  std::vector<ReadOutcome> seen = ReadUntilFrame(src.get(), &f, 4);
  EXPECT_THAT(seen, ::testing::Contains(ReadOutcome::kDisconnected));
  EXPECT_THAT(seen, ::testing::Not(::testing::Contains(ReadOutcome::kFrame)));
  // Back: the rest of frame 1 (its end, stale now) must not complete anything.
  script->present = true;
  script->hotplug.push_back({true, {0x2bc5, 0x0401, "AY42", 1, 9}});
  const std::vector<uint8_t> b1 = FrameBytes(1);
  st.packets.push_back(Packet(UvcPayload(1, true, Pts(1), b1.data() + 80, 16)));
  st.Frame(2, 40);
  st.FlushTo(script.get(), 3);
  // Then three failed transfers in a row (the frame in progress lost data): reset, restart.
  st.packets.push_back(Packet(UvcPayload(3, false, Pts(3), FrameBytes(3).data(), 40)));
  st.FlushTo(script.get(), 3);
  for (int i = 0; i < 3; ++i) script->transfers.push_back({UsbTransfer::Result::kError, {}, {}});
  st.Frame(4, 40);
  st.FlushTo(script.get(), 3);
  std::vector<int> got;
  for (const Frame& g : ReadAll(src.get())) got.push_back(FrameNumber(g));
  // The tail of frame 1 (16 bytes and an EOF, after the reconnect) is a short frame, dropped;
  // frame 3's start was forgotten by the reset.
  EXPECT_EQ(got, (std::vector<int>{2, 4}));
  const SourceHealth h = src->health();
  EXPECT_EQ(h.disconnects, 1);
  EXPECT_EQ(h.reconnects, 1);
  EXPECT_EQ(h.frames, 3);
  EXPECT_EQ(h.counters.at("uvc_dropped_short"), 1);
  EXPECT_EQ(h.counters.at("usb_resets"), 1);
  EXPECT_EQ(script->resets, 1);
  EXPECT_EQ(script->streams, 3);  // start, reconnect, after the reset
  EXPECT_EQ(script->last_config.alt_setting, 1);
  EXPECT_EQ(script->opens, 2);
  EXPECT_EQ(script->closes, 1);
}

TEST(UsbSourceIsoTest, ChoosesTheAlternateSettingForTheBandwidth) {
  // Full speed (1000 intervals/s), alternate settings of 16, 24 and 64 bytes per interval. A
  // 96-byte frame at fps needs ceil(96·fps/1000) + 12 (header) bytes per interval.
  struct Case {
    double fps;
    int alt;
  };
  for (const Case c : {Case{30, 1}, Case{100, 2}, Case{500, 3}, Case{1000, 3}}) {
    auto script = std::make_shared<UsbScript>();
    script->endpoint_info = IsoEndpoint({{3, 64}, {1, 16}, {2, 24}}, 1000);
    auto src = MakeSource(script, "usb:2bc5:0401:AY42?endpoint=130&fps=" + std::to_string(static_cast<int>(c.fps)));
    ASSERT_OK(src->Start());
    const int need = static_cast<int>(std::ceil(kFrameBytes * c.fps / 1000)) + 12;
    EXPECT_EQ(script->last_config.alt_setting, c.alt) << c.fps;
    const SourceHealth h = src->health();
    EXPECT_EQ(h.counters.at("usb_iso_need_bytes"), need);
    EXPECT_EQ(h.counters.count("usb_iso_bandwidth_short"), need > 64 ? 1u : 0u) << c.fps;
    EXPECT_EQ(h.counters.at("usb_iso_packet_bytes"), script->last_config.packet_bytes);
  }
  // alt= overrides; one that does not exist, or transfer= against the descriptor, fails at Start
  // naming the URI.
  auto script = std::make_shared<UsbScript>();
  script->endpoint_info = IsoEndpoint({{1, 16}, {2, 24}}, 1000);
  auto src = MakeSource(script, "usb:2bc5:0401:AY42?endpoint=130&alt=2");
  ASSERT_OK(src->Start());
  EXPECT_EQ(script->last_config.packet_bytes, 24);
  for (const char* bad : {"usb:2bc5:0401:AY42?endpoint=130&alt=7", "usb:2bc5:0401:AY42?endpoint=130&transfer=bulk",
                          "usb:2bc5:0401:AY42?endpoint=131"}) {
    auto s2 = MakeSource(script, bad);
    const Status st = s2->Start();
    EXPECT_FALSE(st.ok()) << bad;
    EXPECT_THAT(st.message(), HasSubstr(bad));
  }
  // A bulk endpoint asked for as iso.
  auto bulk = std::make_shared<UsbScript>();
  auto s3 = MakeSource(bulk, "usb:2bc5:0401:AY42?endpoint=130&transfer=iso");
  const Status st = s3->Start();
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(st.message(), HasSubstr("is bulk"));
}

TEST(LibusbTransportTest, EnumeratesAndReportsAMissingDeviceByUri) {
  // This machine has no USB bar; the real transport must still work as far as it can.
  Result<std::unique_ptr<UsbTransport>> t = MakeLibusbTransport();
  if (!t.ok()) {
    EXPECT_EQ(t.status().code(), StatusCode::kUnavailable);  // no usbfs here: a clear error, no crash
    EXPECT_THAT(t.status().message(), HasSubstr("libusb_init"));
    std::printf("libusb: %s\n", t.status().message().c_str());
    return;
  }
  const std::vector<UsbDeviceInfo> devices = (*t)->Enumerate();
  std::printf("libusb: %zu USB devices enumerated\n", devices.size());
  EXPECT_TRUE((*t)->TakeHotplugEvents().empty());
  // Without an open device the stream calls fail cleanly.
  EXPECT_EQ((*t)->DescribeEndpoint(0x81).status().code(), StatusCode::kNotFound);
  UsbStreamConfig iso;
  iso.type = UsbTransferType::kIsochronous;
  EXPECT_EQ((*t)->StartStream(iso).code(), StatusCode::kNotFound);
  EXPECT_EQ((*t)->Next(Ms(1)).result, UsbTransfer::Result::kNoDevice);
  std::vector<uint8_t> probe(48, 0);
  UsbControlRequest get_cur{0xa1, 0x81, 0x0100, 1};
  EXPECT_EQ((*t)->Control(get_cur, probe).status().code(), StatusCode::kNotFound);
  (*t)->Close();
  for (const char* uri : {"usb:ffff:fffe:NOPE", "usb:ffff:fffe:NOPE?transfer=iso&transfers=8&packets=64"}) {
    SensorSourceSpec spec;
    ASSERT_OK_AND_ASSIGN(spec.depth, ParseSourceUri(uri));
    calib::Rig rig;
    rig.sensors.push_back(UsbSensor());
    SourceContext context;
    ASSERT_OK_AND_ASSIGN(std::unique_ptr<SensorSource> src, OpenSensorSource(spec, rig, 0, &context));
    const Status start = src->Start();
    EXPECT_EQ(start.code(), StatusCode::kNotFound);
    EXPECT_THAT(start.message(), HasSubstr(uri));
  }
}

}  // namespace
}  // namespace holocap::capture
