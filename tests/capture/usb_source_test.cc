// usb: sources through a scripted UsbTransport: UVC-style payload assembly, removal during
// streaming, hotplug arrival and removal, transfer errors and device reset; and the real libusb
// transport as far as this machine allows (enumeration, a device that is not there).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstring>
#include <deque>

#include "capture/source/source_factory.h"
#include "capture/source/usb_source.h"
#include "support/test_env.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
using Ms = std::chrono::milliseconds;

constexpr int kW = 8, kH = 6;

struct Script {
  std::deque<UsbTransfer> transfers;   // what Next() returns, in order (empty: kTimedOut)
  std::deque<UsbHotplugEvent> hotplug;
  bool present = true;                 // Enumerate() lists the device
  bool reset_fails = false;
  int opens = 0, closes = 0, resets = 0, streams = 0;
  bool open = false;
};

class ScriptedTransport final : public UsbTransport {
 public:
  explicit ScriptedTransport(std::shared_ptr<Script> s) : s_(std::move(s)) {}
  std::vector<UsbDeviceInfo> Enumerate() override {
    if (!s_->present) return {{0x1234, 0x0001, "OTHER", 1, 2}};
    return {{0x1234, 0x0001, "OTHER", 1, 2}, {0x2bc5, 0x0401, "AY42", 1, 7}};
  }
  Status Open(const UsbDeviceInfo& d) override {
    if (!s_->present) return NotFoundError("gone");
    EXPECT_EQ(d.serial, "AY42");
    ++s_->opens;
    s_->open = true;
    return OkStatus();
  }
  void Close() override {
    if (s_->open) ++s_->closes;
    s_->open = false;
  }
  Status Reset() override {
    ++s_->resets;
    return s_->reset_fails ? NotFoundError("re-enumerated") : OkStatus();
  }
  Status StartStream(uint8_t endpoint, size_t) override {
    EXPECT_EQ(endpoint, 0x82);
    ++s_->streams;
    return OkStatus();
  }
  UsbTransfer Next(Ms) override {
    if (!s_->open) return {UsbTransfer::Result::kNoDevice, {}};
    if (s_->transfers.empty()) return {UsbTransfer::Result::kTimedOut, {}};
    UsbTransfer t = std::move(s_->transfers.front());
    s_->transfers.pop_front();
    return t;
  }
  std::vector<UsbHotplugEvent> TakeHotplugEvents() override {
    std::vector<UsbHotplugEvent> out(s_->hotplug.begin(), s_->hotplug.end());
    s_->hotplug.clear();
    return out;
  }

 private:
  std::shared_ptr<Script> s_;
};

// Frame `n`'s depth: counts n*100 + pixel index.
std::vector<uint8_t> FrameBytes(int n) {
  std::vector<uint8_t> b(kW * kH * 2);
  for (int i = 0; i < kW * kH; ++i) {
    const uint16_t v = static_cast<uint16_t>(n * 100 + i);
    std::memcpy(&b[2 * i], &v, 2);
  }
  return b;
}

// Frame n in 3 payloads with UVC headers (FID = n % 2, PTS = 1000 + 33333·n µs, EOF on the last).
void PushFrame(Script* s, int n, bool error_flag = false) {
  const std::vector<uint8_t> bytes = FrameBytes(n);
  const size_t chunk = bytes.size() / 3;
  for (int c = 0; c < 3; ++c) {
    UsbTransfer t;
    const uint32_t pts = 1000 + 33333u * n;
    uint8_t flags = static_cast<uint8_t>((n % 2) | 0x04 | (c == 2 ? 0x02 : 0) | (error_flag && c == 1 ? 0x40 : 0));
    t.data = {12, flags, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
    std::memcpy(&t.data[2], &pts, 4);
    t.data.insert(t.data.end(), bytes.begin() + c * chunk, bytes.begin() + (c + 1) * chunk);
    s->transfers.push_back(std::move(t));
  }
}

calib::Sensor UsbSensor() {
  calib::Sensor s;
  s.id = "bar0";
  s.depth = CameraModel::Pinhole(kW, kH, 8, 8, 3.5, 2.5);
  s.color = s.depth;
  return s;
}

std::unique_ptr<UsbSource> MakeSource(std::shared_ptr<Script> script) {
  auto uri = ParseSourceUri("usb:2bc5:0401:AY42?endpoint=130");
  EXPECT_TRUE(uri.ok());
  auto src = UsbSource::Open(*uri, UsbSensor(), 0, std::make_unique<ScriptedTransport>(script));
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

void ExpectFrame(const Frame& f, int n) {
  ASSERT_EQ(f.depth.width(), kW);
  std::vector<uint8_t> got(kW * kH * 2);
  std::memcpy(got.data(), f.depth.counts.data(), got.size());
  EXPECT_EQ(got, FrameBytes(n));
  EXPECT_EQ(f.stamp_ns, (1000 + 33333ll * n) * 1000);
}

TEST(UsbSourceTest, AssemblesUvcPayloadsIntoFrames) {
  auto script = std::make_shared<Script>();
  for (int n = 0; n < 5; ++n) PushFrame(script.get(), n);
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  for (int n = 0; n < 5; ++n) {
    Frame f;
    ReadUntilFrame(src.get(), &f);
    ExpectFrame(f, n);
  }
  EXPECT_EQ(src->health().frames, 5);
  EXPECT_EQ(src->health().incomplete, 0);
}

TEST(UsbSourceTest, RemovalDuringStreamingThenArrivalReconnects) {
  auto script = std::make_shared<Script>();
  PushFrame(script.get(), 0);
  PushFrame(script.get(), 1);
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  Frame f;
  ReadUntilFrame(src.get(), &f);
  ExpectFrame(f, 0);
  // Pulled out after the first payload of frame 1.
  script->transfers.erase(script->transfers.begin() + 1, script->transfers.end());
  script->transfers.push_back({UsbTransfer::Result::kNoDevice, {}});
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
  auto script = std::make_shared<Script>();
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  script->hotplug.push_back({false, {0x1234, 0x0001, "OTHER", 1, 2}});  // not ours
  Frame f;
  PushFrame(script.get(), 0);
  ReadUntilFrame(src.get(), &f);
  ExpectFrame(f, 0);
  script->hotplug.push_back({false, {0x2bc5, 0x0401, "AY42", 1, 7}});
  script->present = false;
  Result<SourceRead> r = src->Read(Ms(1));
  ASSERT_OK(r.status());
  EXPECT_EQ(r->outcome, ReadOutcome::kDisconnected);
  EXPECT_EQ(script->closes, 1);
  EXPECT_EQ(src->health().disconnects, 1);
}

TEST(UsbSourceTest, TransferErrorsResetTheDeviceAndBrokenFramesAreDropped) {
  auto script = std::make_shared<Script>();
  auto src = MakeSource(script);
  ASSERT_OK(src->Start());
  PushFrame(script.get(), 0, /*error_flag=*/true);  // ERR bit: dropped
  for (int i = 0; i < 3; ++i) script->transfers.push_back({UsbTransfer::Result::kError, {}});
  script->transfers.push_back({UsbTransfer::Result::kCompleted, {1}});  // bad header
  PushFrame(script.get(), 1);
  Frame f;
  ReadUntilFrame(src.get(), &f);
  ExpectFrame(f, 1);
  SourceHealth h = src->health();
  EXPECT_EQ(script->resets, 1);
  EXPECT_EQ(script->streams, 2);  // restarted after the reset
  EXPECT_EQ(h.counters["usb_resets"], 1);
  EXPECT_EQ(h.counters["usb_bad_headers"], 1);
  EXPECT_GE(h.incomplete, 1);
  EXPECT_EQ(h.frames, 1);
  // A reset after which the device is gone is a removal.
  script->reset_fails = true;
  script->present = false;
  for (int i = 0; i < 3; ++i) script->transfers.push_back({UsbTransfer::Result::kError, {}});
  std::vector<ReadOutcome> seen = ReadUntilFrame(src.get(), &f, 5);
  EXPECT_THAT(seen, ::testing::Contains(ReadOutcome::kDisconnected));
  EXPECT_EQ(src->health().disconnects, 1);
}

TEST(UsbSourceTest, UriErrorsNameTheUri) {
  auto script = std::make_shared<Script>();
  for (const char* bad : {"usb:2bc5", "usb:xyz:0401", "usb:2bc5:0401?endpoint=1"}) {
    auto uri = ParseSourceUri(bad);
    ASSERT_OK(uri.status());
    const Status s = UsbSource::Open(*uri, UsbSensor(), 0, std::make_unique<ScriptedTransport>(script)).status();
    EXPECT_FALSE(s.ok());
    EXPECT_THAT(s.message(), HasSubstr(bad));
  }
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
  SensorSourceSpec spec;
  ASSERT_OK_AND_ASSIGN(spec.depth, ParseSourceUri("usb:ffff:fffe:NOPE"));
  calib::Rig rig;
  rig.sensors.push_back(UsbSensor());
  SourceContext context;
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SensorSource> src, OpenSensorSource(spec, rig, 0, &context));
  const Status start = src->Start();
  EXPECT_EQ(start.code(), StatusCode::kNotFound);
  EXPECT_THAT(start.message(), HasSubstr("usb:ffff:fffe:NOPE"));
}

}  // namespace
}  // namespace holocap::capture
