// The UVC SCR clock (uvc_clock.h): a noiseless line across a 32-bit wrap is recovered exactly,
// and through a UvcStream with scripted bulk payloads (PTS + SCR headers, a device clock of
// 48 MHz + 40 ppm against the host, host receive times jittered uniformly by ±2 ms, the STC
// wrapping 6 s in) frame stamps land within 0.2 ms of the true host time once the window has
// filled, where the raw receive times are off by up to 2 ms. Built in capture_test and
// usb_asan_test.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>

#include "capture/source/uvc_clock.h"
#include "capture/source/uvc_stream.h"
#include "scripted_usb_transport.h"

namespace holocap::capture {
namespace {

using Ms = std::chrono::milliseconds;

TEST(UvcClockTest, ANoiselessLineAcrossTheWrapMapsExactly) {
  UvcClock clock(/*window=*/64, /*min_samples=*/4);
  EXPECT_FALSE(clock.ToHost(0).has_value());
  const double rate = 48e6 * (1 + 40e-6);  // ticks per host second
  const uint64_t start = (1ull << 32) - 24'000'000;  // wraps 0.5 s in
  auto ticks = [&](double t) { return static_cast<uint32_t>((start + static_cast<uint64_t>(std::llround(t * rate))) & 0xffffffffu); };
  const int64_t host0 = 5'000'000'000;
  bool wrapped = false;
  uint32_t prev = ticks(0);
  double worst = 0;
  for (int i = 0; i < 100; ++i) {
    const double t = i * 0.01;
    const uint32_t stc = ticks(t);
    wrapped |= stc < prev;
    prev = stc;
    clock.AddSample(stc, host0 + static_cast<int64_t>(std::llround(t * 1e9)));
    if (i >= 4) {
      const double pts_t = t - 0.005;  // a PTS between two samples, on either side of the wrap
      auto h = clock.ToHost(ticks(pts_t));
      ASSERT_TRUE(h.has_value());
      worst = std::max(worst, std::abs(static_cast<double>(*h - host0) - pts_t * 1e9));
    }
  }
  EXPECT_TRUE(wrapped);
  EXPECT_LT(worst, 1000.0) << "ns";  // rounding of the ticks only (1 tick = 21 ns)
  EXPECT_NEAR(clock.ticks_per_second(), rate, rate * 1e-7);
  clock.Reset();
  EXPECT_EQ(clock.samples(), 0u);
  EXPECT_FALSE(clock.ToHost(0).has_value());
}

constexpr int kW = 8, kH = 4;
constexpr size_t kFrameBytes = kW * kH * 2;
constexpr int kPayloads = 16;  // per frame

// A payload with a 12-byte header: FID, EOF, PTS and SCR (STC + SOF).
std::vector<uint8_t> ScrPayload(int fid, bool eof, uint32_t pts, uint32_t stc, uint16_t sof, const uint8_t* d,
                                size_t n) {
  std::vector<uint8_t> p(12 + n, 0);
  p[0] = 12;
  p[1] = static_cast<uint8_t>((fid & 1) | (eof ? 0x02 : 0) | 0x04 | 0x08);
  std::memcpy(&p[2], &pts, 4);
  std::memcpy(&p[6], &stc, 4);
  std::memcpy(&p[10], &sof, 2);
  if (n > 0) std::memcpy(&p[12], d, n);
  return p;
}

TEST(UvcClockTest, FrameStampsFollowTheDeviceClockNotTheUsbJitter) {
  auto s = std::make_shared<UsbScript>();
  s->endpoint = 0x81;
  const double rate = 48e6 * (1 + 40e-6);
  const uint64_t stc0 = (1ull << 32) - static_cast<uint64_t>(6 * rate);  // wraps 6 s in
  const int64_t host0 = 1'000'000'000'000;                              // ns of the steady clock
  const double latency = 1e-3;                                          // constant USB delay, s
  auto ticks = [&](double t) { return static_cast<uint32_t>((stc0 + static_cast<uint64_t>(std::llround(t * rate))) & 0xffffffffu); };
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> jitter(-2e-3, 2e-3);
  const int frames = 400;  // 13.3 s at 30 fps
  std::vector<uint8_t> bytes(kFrameBytes, 7);
  const size_t chunk = kFrameBytes / kPayloads;
  bool wrapped = false;
  uint32_t prev = ticks(0);
  for (int k = 0; k < frames; ++k) {
    const double tk = k / 30.0;  // exposure start, host seconds
    for (int j = 0; j < kPayloads; ++j) {
      const double tj = tk + 5e-3 + j * 1.5e-3;  // the payload leaves the device
      const uint32_t stc = ticks(tj);
      wrapped |= stc < prev;
      prev = stc;
      UsbTransfer t;
      t.data = ScrPayload(k % 2, j == kPayloads - 1, ticks(tk), stc, static_cast<uint16_t>(k * 33 & 0x7ff),
                          bytes.data() + j * chunk, chunk);
      t.received = std::chrono::steady_clock::time_point(
          std::chrono::nanoseconds(host0 + std::llround((tj + latency + jitter(rng)) * 1e9)));
      s->transfers.push_back(std::move(t));
    }
  }
  ASSERT_TRUE(wrapped);
  auto uri = ParseSourceUri("usb:2bc5:0401:AY42?endpoint=129&probe=0");
  ASSERT_TRUE(uri.ok());
  auto opts = ParseUvcStreamOptions(*uri, kW, kH, /*color=*/false);
  ASSERT_TRUE(opts.ok()) << opts.status().message();
  UvcStream stream(uri->text, *opts, std::make_unique<ScriptedUsbTransport>(s));
  ASSERT_TRUE(stream.Open().ok());
  const int filled = 2048 / kPayloads + 1;  // the first frame whose PTS maps through a full window
  double worst_fit = 0, worst_raw = 0, worst_early = 0;
  for (int k = 0; k < frames; ++k) {
    UvcPayloadAssembler::Frame f;
    ASSERT_EQ(stream.Next(Ms(100), &f), UvcStream::Outcome::kFrame) << "frame " << k;
    ASSERT_NE(f.host_ns, 0);
    const double truth = host0 + (k / 30.0 + latency) * 1e9;
    // The raw alternative: the first payload's receive time, 5 ms after exposure start.
    const double raw = std::abs(static_cast<double>(f.received_ns) - 5e6 - truth);
    const double err = std::abs(static_cast<double>(f.host_ns) - truth);
    if (k >= filled) {
      worst_fit = std::max(worst_fit, err);
      worst_raw = std::max(worst_raw, raw);
    } else if (k >= 16) {
      worst_early = std::max(worst_early, err);
    }
  }
  std::printf("SCR clock: %d frames after the window filled, worst |stamp - truth| %.3f ms (raw receive time: %.3f ms); "
              "frames 16..%d (window filling) worst %.3f ms\n",
              frames - filled, worst_fit / 1e6, worst_raw / 1e6, filled - 1, worst_early / 1e6);
  EXPECT_LT(worst_fit, 0.2e6);
  EXPECT_GT(worst_raw, 1.0e6);  // the jitter the fit removes is there
  EXPECT_EQ(stream.stats().counters.at("uvc_clock_mapped_frames"), frames);
}

}  // namespace
}  // namespace holocap::capture
