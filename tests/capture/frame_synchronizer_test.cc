// FrameSynchronizer: sets by timestamp, sync-loss detection with injected offset and drift
// (synthetic and from replay sources), re-admission, the frame-arrival watchdog.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <random>

#include "capture/source/replay_source.h"
#include "capture/sync/frame_synchronizer.h"
#include "support/test_env.h"
#include "test_sequences.h"

namespace holocap::capture {
namespace {

constexpr int64_t kPeriod = 33'333'333;  // 30 fps
constexpr int64_t kT0 = 5'000'000'000;
constexpr int64_t kLatency = 2'000'000;  // arrival = true capture time + 2 ms

struct SimRun {
  std::vector<SyncedSet> sets;
  std::vector<SyncEvent> events;
};

Frame Stamped(int bar, int64_t stamp) {
  Frame f;
  f.sensor_index = bar;
  f.stamp_ns = stamp;
  return f;
}

// 8 bars, `frames` frames; stamp_of(bar, frame, true_ns) gives the (faulty) stamp, silent(bar,
// frame) drops a frame. Frames arrive kLatency after their true time (plus 0.1 ms per bar); the
// consumer polls every 1/4 period.
template <class StampFn, class SilentFn>
SimRun Simulate(FrameSynchronizer* sync, int frames, StampFn stamp_of, SilentFn silent) {
  SimRun run;
  std::mt19937 prng(7);
  std::uniform_int_distribution<int64_t> jitter(-500'000, 500'000);  // ±0.5 ms hardware-sync jitter
  for (int f = 0; f < frames; ++f) {
    const int64_t t = kT0 + f * kPeriod;
    for (int b = 0; b < sync->bars(); ++b) {
      const int64_t true_ns = t + jitter(prng);
      if (!silent(b, f)) sync->Push(Stamped(b, stamp_of(b, f, true_ns)), true_ns + kLatency + b * 100'000);
    }
    for (int q = 1; q <= 4; ++q)
      for (SyncedSet& s : sync->Poll(t + kLatency + q * kPeriod / 4)) run.sets.push_back(std::move(s));
    for (const SyncEvent& e : sync->TakeEvents()) run.events.push_back(e);
  }
  for (SyncedSet& s : sync->Flush()) run.sets.push_back(std::move(s));
  return run;
}

std::unique_ptr<FrameSynchronizer> MakeSync(int bars = 8) {
  auto sync = FrameSynchronizer::Create(std::vector<int64_t>(bars, 0), {});
  EXPECT_TRUE(sync.ok());
  return std::move(*sync);
}

TEST(FrameSynchronizerTest, InSyncBarsGiveCompleteSetsInOrder) {
  auto sync = MakeSync();
  const SimRun run = Simulate(sync.get(), 90, [](int, int, int64_t t) { return t; }, [](int, int) { return false; });
  ASSERT_EQ(run.sets.size(), 90u);
  for (size_t i = 0; i < run.sets.size(); ++i) {
    EXPECT_EQ(run.sets[i].set.index, static_cast<int64_t>(i));
    EXPECT_EQ(run.sets[i].set.frames.size(), 8u);
    EXPECT_TRUE(run.sets[i].missing.empty());
    EXPECT_NEAR(static_cast<double>(run.sets[i].set.rig_time_ns - (kT0 + static_cast<int64_t>(i) * kPeriod)), 0, 5e5);
  }
  EXPECT_TRUE(run.events.empty());
}

TEST(FrameSynchronizerTest, StepOffsetIsExcludedWithin100MsAndReadmitted) {
  auto sync = MakeSync();
  // Bar 3 jumps 10 ms (> 8.33 ms, a quarter period) at frame 30 and is back in sync at frame 60.
  auto stamp = [](int b, int f, int64_t t) { return b == 3 && f >= 30 && f < 60 ? t + 10'000'000 : t; };
  const SimRun run = Simulate(sync.get(), 90, stamp, [](int, int) { return false; });
  ASSERT_EQ(run.events.size(), 2u);
  EXPECT_EQ(run.events[0].kind, SyncEvent::Kind::kLostSync);
  EXPECT_EQ(run.events[0].bar, 3);
  const int64_t crossed = kT0 + 30 * kPeriod + kLatency;  // arrival-clock time of the jump
  const double latency_ms = (run.events[0].at_ns - crossed) / 1e6;
  std::printf("step offset: excluded %.1f ms after the jump (3 frames at 30 fps)\n", latency_ms);
  EXPECT_LE(latency_ms, 100.0);
  EXPECT_EQ(run.events[1].kind, SyncEvent::Kind::kResynced);
  EXPECT_EQ(run.events[1].bar, 3);
  ASSERT_EQ(run.sets.size(), 90u);
  // Frames 30, 31 are off-slot (not in their sets), 32..62 exclude bar 3, 63.. have it again.
  for (int f = 0; f < 90; ++f) {
    const SyncedSet& s = run.sets[f];
    const bool has3 = s.set.ForSensor(3) != nullptr;
    EXPECT_EQ(has3, f < 30 || f >= 62) << "frame " << f;
    const bool excluded3 = std::find(s.excluded.begin(), s.excluded.end(), 3) != s.excluded.end();
    EXPECT_EQ(excluded3, f >= 32 && f < 62) << "frame " << f;
    EXPECT_GE(s.set.frames.size(), 7u);
  }
  EXPECT_EQ(sync->status(3).sync_losses, 1);
  EXPECT_EQ(sync->status(3).state, BarState::kOk);
  // Every cell without bar 3 has one cause: frames 30..59 are off their slots (admitted or not),
  // 60 and 61 are in their slots but bar 3 is still recovering.
  EXPECT_EQ(sync->status(3).off_slot, 30);
  EXPECT_EQ(sync->status(3).recovering, 2);
  EXPECT_EQ(sync->status(3).in_sets, 58);  // 0..29 and 62..89: 30 + 2 + 58 = 90 frames
}

TEST(FrameSynchronizerTest, DriftingClockIsExcludedWithin100MsOfPassingAQuarterPeriod) {
  auto sync = MakeSync();
  // Bar 5 drifts 20000 ppm (0.67 ms per frame) from frame 10: it passes 8.33 ms 12.5 frames later.
  const double drift = 20000e-6;
  const int64_t base = kT0 + 10 * kPeriod;
  auto stamp = [&](int b, int f, int64_t t) {
    return b == 5 && f >= 10 ? t + static_cast<int64_t>(drift * static_cast<double>(t - base)) : t;
  };
  const SimRun run = Simulate(sync.get(), 40, stamp, [](int, int) { return false; });
  ASSERT_GE(run.events.size(), 1u);
  EXPECT_EQ(run.events[0].kind, SyncEvent::Kind::kLostSync);
  EXPECT_EQ(run.events[0].bar, 5);
  const double crossed = base + (kPeriod / 4.0) / drift + kLatency;  // arrival-clock time of the crossing
  const double latency_ms = (run.events[0].at_ns - crossed) / 1e6;
  std::printf("drift 20000 ppm: excluded %.1f ms after its offset passed a quarter period\n", latency_ms);
  EXPECT_GE(latency_ms, 0.0);
  EXPECT_LE(latency_ms, 100.0);
  for (const SyncedSet& s : run.sets) {
    if (s.set.rig_time_ns > run.events[0].rig_ns) {
      EXPECT_EQ(s.set.ForSensor(5), nullptr);
    }
  }
}

TEST(FrameSynchronizerTest, WatchdogFlagsASilentBarWithinThreePeriodsAndItReturns) {
  auto sync = MakeSync();
  // Bar 2 delivers nothing for frames 20..39.
  const SimRun run = Simulate(sync.get(), 60, [](int, int, int64_t t) { return t; },
                           [](int b, int f) { return b == 2 && f >= 20 && f < 40; });
  ASSERT_EQ(run.events.size(), 2u);
  EXPECT_EQ(run.events[0].kind, SyncEvent::Kind::kSilent);
  EXPECT_EQ(run.events[0].bar, 2);
  // Its frame 20 was due (at the latest) 2.5 ms after frame 20's time; the watchdog polls every 1/4 period.
  const int64_t due = kT0 + 20 * kPeriod + kLatency + 200'000 + 500'000;
  const double periods = static_cast<double>(run.events[0].at_ns - due) / kPeriod;
  std::printf("silent bar flagged %.2f periods after its missed frame was due\n", periods);
  EXPECT_LE(periods, 3.0);
  EXPECT_EQ(run.events[1].kind, SyncEvent::Kind::kReturned);
  ASSERT_EQ(run.sets.size(), 60u);
  for (int f = 0; f < 60; ++f) {
    EXPECT_EQ(run.sets[f].set.ForSensor(2) != nullptr, f < 20 || f >= 40) << f;
    EXPECT_EQ(run.sets[f].set.frames.size(), (f < 20 || f >= 40) ? 8u : 7u) << f;
  }
  // The 7 others lost nothing.
  for (int b = 0; b < 8; ++b) {
    if (b != 2) {
      EXPECT_EQ(sync->status(b).in_sets, 60);
    }
  }
}

TEST(FrameSynchronizerTest, LatePollKeepsTheFramesOfBarsThatWentQuietAfterDeliveringThem) {
  // The consumer is descheduled for 3.5 periods after frame 1: every bar has been quiet longer
  // than the watchdog allows by the time it polls, but 7 of them delivered frame 1, whose set
  // (bar 5 never sent it) is due. The set leaves with those 7 frames; then the bars go silent.
  auto sync = MakeSync();
  for (int f = 0; f < 2; ++f)
    for (int b = 0; b < 8; ++b)
      if (f == 0 || b != 5) sync->Push(Stamped(b, kT0 + f * kPeriod), kT0 + f * kPeriod + kLatency);
  const std::vector<SyncedSet> sets = sync->Poll(kT0 + kPeriod + kLatency + 7 * kPeriod / 2);
  ASSERT_EQ(sets.size(), 2u);
  EXPECT_EQ(sets[0].set.frames.size(), 8u);
  EXPECT_EQ(sets[1].set.frames.size(), 7u);
  EXPECT_THAT(sets[1].missing, ::testing::ElementsAre(5));
  EXPECT_TRUE(sets[1].excluded.empty());
  int silent = 0;
  for (const SyncEvent& e : sync->TakeEvents()) silent += e.kind == SyncEvent::Kind::kSilent;
  EXPECT_EQ(silent, 8);
  for (int b = 0; b < 8; ++b) {
    EXPECT_EQ(sync->status(b).state, BarState::kSilent) << b;
    EXPECT_EQ(sync->status(b).recovering, 0) << b;
  }
}

TEST(FrameSynchronizerTest, ReplaySourceWithInjectedOffsetIsExcluded) {
  // 8 replayed bars; bar 6's URI shifts its stamps by 12 ms from its frame 15.
  testing::ScratchDir dir;
  calib::Rig rig = testing_support::SmallRig();
  while (rig.sensors.size() < 8) {
    calib::Sensor s = rig.sensors[0];
    s.id = "bar" + std::to_string(rig.sensors.size());
    rig.sensors.push_back(s);
  }
  {
    ASSERT_OK_AND_ASSIGN(auto writer, SequenceWriter::Create(dir / "seq", {.name = "eight"}, rig));
    for (int f = 0; f < 30; ++f) {
      FrameSet set;
      set.index = f;
      set.rig_time_ns = kT0 + f * kPeriod;
      for (int b = 0; b < 8; ++b) {
        Frame fr = testing_support::RandomFrame(rig, b % 2, f, false);
        fr.sensor_index = b;
        fr.stamp_ns = set.rig_time_ns + b * 1000;
        set.frames.push_back(std::move(fr));
      }
      ASSERT_OK(writer->WriteFrameSet(set));
    }
    ASSERT_OK(writer->Finish());
  }
  std::vector<std::unique_ptr<ReplaySource>> sources;
  for (int b = 0; b < 8; ++b) {
    std::string uri = "replay:" + (dir / "seq").string() + "?realtime=0";
    if (b == 6) uri += "&offset_ns=12000000&fault_from_frame=15";
    ASSERT_OK_AND_ASSIGN(SourceUri u, ParseSourceUri(uri));
    ASSERT_OK_AND_ASSIGN(auto src, ReplaySource::Open(u, rig.sensors[b], b));
    ASSERT_OK(src->Start());
    sources.push_back(std::move(src));
  }
  auto sync = MakeSync();
  std::vector<SyncedSet> sets;
  for (int f = 0; f < 30; ++f) {
    const int64_t arrival = kT0 + f * kPeriod + kLatency;
    for (int b = 0; b < 8; ++b) {
      ASSERT_OK_AND_ASSIGN(SourceRead r, sources[b]->Read(std::chrono::milliseconds(10)));
      ASSERT_EQ(r.outcome, ReadOutcome::kFrame);
      sync->Push(std::move(r.frame), arrival);
    }
    for (SyncedSet& s : sync->Poll(arrival)) sets.push_back(std::move(s));
  }
  const std::vector<SyncEvent> events = sync->TakeEvents();
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, SyncEvent::Kind::kLostSync);
  EXPECT_EQ(events[0].bar, 6);
  const double latency_ms = (events[0].at_ns - (kT0 + 15 * kPeriod + kLatency)) / 1e6;
  std::printf("replay bar6 +12 ms: excluded %.1f ms after the jump\n", latency_ms);
  EXPECT_LE(latency_ms, 100.0);
  EXPECT_NEAR(static_cast<double>(sync->status(6).last_offset_ns), 12e6, 1e4);
  ASSERT_EQ(sets.size(), 30u);
  EXPECT_EQ(sets[14].set.frames.size(), 8u);
  EXPECT_EQ(sets[29].set.frames.size(), 7u);
}

TEST(FrameSynchronizerTest, OptionsAreValidated) {
  FrameSynchronizerOptions o;
  o.lost_sync_periods = 0.7;
  EXPECT_THAT(FrameSynchronizer::Create({0}, o).status().message(), ::testing::HasSubstr("lost_sync_periods"));
  EXPECT_FALSE(FrameSynchronizer::Create({}, {}).ok());
}

}  // namespace
}  // namespace holocap::capture
