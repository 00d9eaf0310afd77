// CaptureSession end to end in real time: paced replay sources on reader threads, one with an
// injected clock offset, measured on the wall clock.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <mutex>

#include "capture/source/replay_source.h"
#include "capture/source/source_factory.h"
#include "capture/sync/capture_session.h"
#include "support/test_env.h"
#include "test_sequences.h"

namespace holocap::capture {
namespace {

namespace fs = std::filesystem;
constexpr int64_t kPeriod = 33'333'333;

// `bars` copies of SmallRig's first sensor, and a take of `frames` frames where every bar has
// every frame.
calib::Rig WriteTake(const fs::path& dir, int bars, int frames) {
  calib::Rig rig = testing_support::SmallRig();
  rig.sensors.resize(1);
  while (static_cast<int>(rig.sensors.size()) < bars) {
    calib::Sensor s = rig.sensors[0];
    s.id = "bar" + std::to_string(rig.sensors.size());
    rig.sensors.push_back(s);
  }
  auto writer = SequenceWriter::Create(dir, {.name = "rt"}, rig);
  EXPECT_TRUE(writer.ok());
  for (int f = 0; f < frames; ++f) {
    FrameSet set;
    set.index = f;
    set.rig_time_ns = 1'000'000'000 + f * kPeriod;
    for (int b = 0; b < bars; ++b) {
      Frame fr = testing_support::RandomFrame(rig, 0, f, false);
      fr.sensor_index = b;
      fr.stamp_ns = set.rig_time_ns;
      set.frames.push_back(std::move(fr));
    }
    EXPECT_TRUE((*writer)->WriteFrameSet(set).ok());
  }
  EXPECT_TRUE((*writer)->Finish().ok());
  return rig;
}

TEST(CaptureSessionTest, RealTimeReplayWithAnOffsetBarIsExcludedWithin100MsOnTheWallClock) {
  testing::ScratchDir dir;
  constexpr int kBars = 4, kFrames = 45, kFaultFrame = 15;
  const calib::Rig rig = WriteTake(dir / "take", kBars, kFrames);
  std::vector<std::unique_ptr<SensorSource>> sources;
  SourceContext context;
  for (int b = 0; b < kBars; ++b) {
    SensorSourceSpec spec;
    std::string uri = "replay:" + (dir / "take").string();
    if (b == 2) uri += "?offset_ns=11000000&fault_from_frame=" + std::to_string(kFaultFrame);
    ASSERT_OK_AND_ASSIGN(spec.depth, ParseSourceUri(uri));
    ASSERT_OK_AND_ASSIGN(auto src, OpenSensorSource(spec, rig, b, &context));
    sources.push_back(std::move(src));
  }
  ASSERT_OK_AND_ASSIGN(auto session, CaptureSession::Create(rig, std::move(sources), {}));
  std::mutex mu;
  std::vector<SyncEvent> events;
  int64_t sets = 0, with_bar2_after = 0;
  const int64_t start = CaptureSession::NowNs();
  CaptureCallbacks cb;
  cb.on_event = [&](const SyncEvent& e) {
    std::lock_guard lock(mu);
    events.push_back(e);
  };
  cb.on_set = [&](SyncedSet&& s) {
    ++sets;
    if (s.set.rig_time_ns >= 1'000'000'000 + (kFaultFrame + 3) * kPeriod && s.set.ForSensor(2)) ++with_bar2_after;
  };
  ASSERT_OK(session->Run(cb));
  ASSERT_GE(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SyncEvent::Kind::kLostSync);
  EXPECT_EQ(events[0].bar, 2);
  // Bar 2's faulty frame kFaultFrame is released kFaultFrame periods after the sources start.
  const double latency_ms = (events[0].at_ns - (start + kFaultFrame * kPeriod)) / 1e6;
  std::printf("real-time replay, bar2 +11 ms from frame %d: excluded %.1f ms (wall clock) after that frame was due; "
              "%lld sets\n",
              kFaultFrame, latency_ms, static_cast<long long>(sets));
  EXPECT_GT(latency_ms, 0.0);
  EXPECT_LE(latency_ms, 100.0);
  EXPECT_EQ(with_bar2_after, 0);
  EXPECT_EQ(sets, kFrames);
  const std::vector<BarLiveStats> stats = session->Stats();
  EXPECT_EQ(stats[2].state, BarState::kOutOfSync);
  EXPECT_NEAR(stats[2].offset_ns, 11e6, 2e6);
  for (int b : {0, 1, 3}) EXPECT_EQ(stats[b].missing, 0);
}

}  // namespace
}  // namespace holocap::capture
