// Recorder: round trip through SequenceReader, kill -9 trials (every acknowledged set readable,
// none duplicated), disk full on a small tmpfs in a private mount namespace, index rebuild.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <random>
#include <thread>

#include "capture/record/recorder.h"
#include "capture/record/sequence_index.h"
#include "capture/sequence.h"
#include "support/test_env.h"
#include "test_sequences.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// Frame set f of the test take: both sensors (sensor 1 drops every 7th frame), deterministic content.
FrameSet TestSet(const calib::Rig& rig, int64_t f) {
  FrameSet set;
  set.index = f;
  set.rig_time_ns = 1'000'000'000 + f * 33'333'333;
  for (int s = 0; s < 2; ++s)
    if (!(s == 1 && f % 7 == 3)) set.frames.push_back(testing_support::RandomFrame(rig, s, f, s == 0 && f % 2 == 0));
  return set;
}

// Checks frame f of the reader against TestSet(f).
void ExpectSetMatches(const SequenceReader& reader, int64_t f) {
  ASSERT_OK_AND_ASSIGN(FrameSet got, reader.ReadFrameSet(f));
  const FrameSet want = TestSet(reader.rig(), f);
  ASSERT_EQ(got.frames.size(), want.frames.size()) << "frame " << f;
  EXPECT_EQ(got.rig_time_ns, want.rig_time_ns);
  for (const Frame& w : want.frames) {
    const Frame* g = got.ForSensor(w.sensor_index);
    ASSERT_NE(g, nullptr);
    EXPECT_EQ(g->stamp_ns, w.stamp_ns);
    EXPECT_EQ(g->depth.counts.pixels(), w.depth.counts.pixels()) << "frame " << f;
    EXPECT_EQ(g->color.pixels(), w.color.pixels());
    EXPECT_EQ(g->mask.empty(), w.mask.empty());
  }
}

TEST(RecorderTest, RecordsAValidSequenceThatReadsBackExactly) {
  testing::ScratchDir dir;
  const calib::Rig rig = testing_support::SmallRig();
  ASSERT_OK_AND_ASSIGN(auto rec, Recorder::Create(dir / "take", {.name = "rec", .fps = 30}, rig));
  std::vector<int64_t> acks;
  rec->set_ack_callback([&](int64_t f) { acks.push_back(f); });
  for (int64_t f = 0; f < 20; ++f) {
    FrameSet s = TestSet(rig, f);
    s.index = 1000 + f;  // ignored: the recorder numbers the sets
    ASSERT_TRUE(rec->Submit(std::move(s)));
  }
  ASSERT_OK(rec->Close());
  EXPECT_EQ(rec->stats().acknowledged, 20);
  EXPECT_GE(rec->stats().syncs, 2);
  ASSERT_EQ(acks.size(), 20u);
  for (int64_t f = 0; f < 20; ++f) EXPECT_EQ(acks[f], f);
  ASSERT_OK_AND_ASSIGN(auto reader, SequenceReader::Open(dir / "take"));
  EXPECT_EQ(reader->info().frame_count, 20);
  EXPECT_EQ(reader->info().name, "rec");
  const SequenceReader::CheckReport check = reader->Check({.deep = true});
  EXPECT_TRUE(check.ok()) << (check.problems.empty() ? "" : check.problems[0]);
  EXPECT_EQ(check.dropped_cells, 3);  // frames 3, 10, 17 of sensor 1
  for (int64_t f = 0; f < 20; ++f) ExpectSetMatches(*reader, f);
  EXPECT_FALSE(Recorder::Create(dir / "take", {.name = "again"}, rig).ok());  // not empty
}

TEST(RecorderTest, FullQueueDropsTheNewSetAndCountsIt) {
  testing::ScratchDir dir;
  const calib::Rig rig = testing_support::SmallRig();
  ASSERT_OK_AND_ASSIGN(auto rec, Recorder::Create(dir / "take", {.name = "q"}, rig, {.queue_sets = 2}));
  int accepted = 0;
  for (int64_t f = 0; f < 50; ++f) accepted += rec->Submit(TestSet(rig, f));
  ASSERT_OK(rec->Close());
  const RecorderStats st = rec->stats();
  EXPECT_EQ(st.submitted, 50);
  EXPECT_EQ(st.acknowledged, accepted);
  EXPECT_EQ(st.dropped_queue_full, 50 - accepted);
  EXPECT_GT(st.dropped_queue_full, 0);
  ASSERT_OK_AND_ASSIGN(auto reader, SequenceReader::Open(dir / "take"));
  EXPECT_EQ(reader->info().frame_count, accepted);
}

// Runs a recorder in a child process, kills it with SIGKILL after a seeded random delay, and
// returns the frames it acknowledged (sent over a pipe after each ack). The delay counts from the
// fork, or, with after_first_ack, from the child's first acknowledgement: then the kill always
// lands while sets are streaming, however slowly the machine (ASan, load) gets the recorder going.
std::vector<int64_t> RecordAndKill(const fs::path& take, int delay_ms, bool after_first_ack) {
  int fds[2];
  EXPECT_EQ(::pipe(fds), 0);
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(fds[0]);
    const calib::Rig rig = testing_support::SmallRig();
    auto rec = Recorder::Create(take, {.name = "killed", .fps = 30}, rig, {.sync_interval_ms = 50});
    if (!rec.ok()) ::_exit(3);
    (*rec)->set_ack_callback([fd = fds[1]](int64_t f) {
      if (::write(fd, &f, sizeof f) != sizeof f) ::_exit(4);
    });
    for (int64_t f = 0; f < 100000; ++f) {
      while (!(*rec)->Submit(TestSet(rig, f))) std::this_thread::sleep_for(std::chrono::microseconds(200));
      if (f % 4 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ::_exit(5);  // never reached within a trial
  }
  ::close(fds[1]);
  std::vector<int64_t> acks;
  int64_t f = 0;
  if (after_first_ack) {
    pollfd pfd{.fd = fds[0], .events = POLLIN, .revents = 0};
    EXPECT_EQ(::poll(&pfd, 1, 30000), 1) << "no acknowledgement within 30 s";
    if (pfd.revents & POLLIN && ::read(fds[0], &f, sizeof f) == sizeof f) acks.push_back(f);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
  EXPECT_EQ(::kill(pid, SIGKILL), 0);
  int status = 0;
  EXPECT_EQ(::waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "child exited early with " << status;
  while (::read(fds[0], &f, sizeof f) == sizeof f) acks.push_back(f);
  ::close(fds[0]);
  return acks;
}

TEST(RecorderTest, KillNineTrialsKeepEveryAcknowledgedSetExactlyOnce) {
  testing::ScratchDir dir;
  std::mt19937 prng(20261213);
  std::uniform_int_distribution<int> delay(40, 200);
  constexpr int kTrials = 50;
  int64_t acked_total = 0, rows_total = 0, stray_total = 0, valid_without_rebuild = 0, before_first_ack = 0;
  int64_t streaming_acked = 0;
  for (int t = 0; t < kTrials; ++t) {
    const fs::path take = dir / ("take" + std::to_string(t));
    // Even trials: killed at a random time from the start, Recorder::Create and the first sets
    // included. Odd trials: a random time after the first acknowledgement, while sets stream.
    const bool streaming = t % 2 == 1;
    const std::vector<int64_t> acks = RecordAndKill(take, delay(prng), streaming);
    if (streaming) {
      ASSERT_FALSE(acks.empty()) << "trial " << t;
      streaming_acked += static_cast<int64_t>(acks.size());
    }
    for (size_t i = 0; i < acks.size(); ++i) ASSERT_EQ(acks[i], static_cast<int64_t>(i)) << "trial " << t;
    valid_without_rebuild += SequenceReader::Open(take).ok();
    if (acks.empty() && !fs::exists(take / "rig.yaml")) {
      ++before_first_ack;  // killed inside Recorder::Create: nothing was acknowledged, nothing to keep
      continue;
    }
    ASSERT_OK_AND_ASSIGN(RebuildIndexReport rebuilt, RebuildSequenceIndex(take));
    if (!acks.empty()) {
      EXPECT_FALSE(rebuilt.from_files) << "trial " << t;  // the header is written before any ack
    }
    before_first_ack += acks.empty();
    ASSERT_OK_AND_ASSIGN(auto reader, SequenceReader::Open(take));
    const SequenceReader::CheckReport check = reader->Check({});
    ASSERT_TRUE(check.ok()) << "trial " << t << ": " << check.problems[0];
    const int64_t rows = reader->info().frame_count;
    // Every acknowledged set is there; at most the one in flight beyond it.
    ASSERT_GE(rows, static_cast<int64_t>(acks.size())) << "trial " << t;
    EXPECT_LE(rows, static_cast<int64_t>(acks.size()) + 1) << "trial " << t;
    // None duplicated: row f holds set f's stamps, so stamps are strictly increasing.
    for (int64_t f = 0; f < rows; ++f) {
      EXPECT_EQ(reader->rows()[f].time_ns, TestSet(reader->rig(), f).rig_time_ns) << "trial " << t;
      if (f > 0) {
        EXPECT_GT(reader->rows()[f].time_ns, reader->rows()[f - 1].time_ns);
      }
    }
    for (int64_t f = 0; f < static_cast<int64_t>(acks.size()); ++f) ExpectSetMatches(*reader, f);
    acked_total += static_cast<int64_t>(acks.size());
    rows_total += rows;
    stray_total += rebuilt.stray_files_removed;
  }
  std::printf("kill -9: %d trials, %lld sets acknowledged (%lld in the %d trials killed while streaming), %lld "
              "readable after rebuild-index, %lld unacknowledged image files removed, %lld/%d sequences valid before "
              "rebuild-index, %lld trials killed before the first ack\n",
              kTrials, static_cast<long long>(acked_total), static_cast<long long>(streaming_acked), kTrials / 2,
              static_cast<long long>(rows_total), static_cast<long long>(stray_total),
              static_cast<long long>(valid_without_rebuild), kTrials, static_cast<long long>(before_first_ack));
  // The streaming trials were killed past their first set (asserted per trial above), so the kills
  // land mid-recording whatever the machine's speed; the sets they kept are checked one by one.
  EXPECT_GT(streaming_acked, kTrials / 2);
}

// In a forked child: a private mount namespace with a 1 MiB tmpfs; records until the disk is full.
// Reports over a pipe: "<acks> <stop_ms> <max_submit_us> <live_sets> <valid> <frame_count>\n<error>".
TEST(RecorderTest, DiskFullStopsWithinOneSecondAndLeavesAValidSequence) {
  int fds[2];
  ASSERT_EQ(::pipe(fds), 0);
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(fds[0]);
    auto report = [&](const std::string& s) {
      if (::write(fds[1], s.data(), s.size()) < 0) {}
      ::_exit(0);
    };
    if (::unshare(CLONE_NEWNS) != 0) report("unshare(CLONE_NEWNS) failed (needs root or user namespaces)");
    if (::mount(nullptr, "/", nullptr, MS_REC | MS_PRIVATE, nullptr) != 0) report("mount --make-rprivate / failed");
    const std::string mnt = "/tmp/holocap-diskfull-" + std::to_string(::getpid());
    fs::create_directories(mnt);
    if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=1m") != 0) report("mount tmpfs failed");
    const calib::Rig rig = testing_support::SmallRig();
    const fs::path take = fs::path(mnt) / "take";
    auto rec = Recorder::Create(take, {.name = "full", .fps = 30}, rig);
    if (!rec.ok()) report("create: " + rec.status().message());
    int64_t live_sets = 0;
    double max_submit_us = 0;
    std::atomic<int64_t> acks{0};
    std::atomic<int64_t> last_ack_ns{0};
    auto now_ns = [] { return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count(); };
    (*rec)->set_ack_callback([&](int64_t) {
      last_ack_ns = now_ns();
      acks = acks + 1;
    });
    int64_t stopped_seen_ns = 0;
    for (int64_t f = 0;; ++f) {
      const auto t0 = Clock::now();
      (*rec)->Submit(TestSet(rig, f));
      max_submit_us = std::max(max_submit_us, std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
      ++live_sets;  // the live side keeps going whatever the recorder does
      if (stopped_seen_ns == 0 && (*rec)->stats().stopped) stopped_seen_ns = now_ns();
      if (stopped_seen_ns != 0 && now_ns() - stopped_seen_ns > 200'000'000) break;  // live goes on 0.2 s more
      std::this_thread::sleep_for(std::chrono::microseconds(500));
      if (f > 20000) report("the disk never filled");
    }
    // The failing write came after the last acknowledged set, so this bounds the stop delay.
    const double stop_ms = (stopped_seen_ns - last_ack_ns.load()) / 1e6;
    const Status err = (*rec)->error();
    (*rec)->Close().IgnoreError();
    auto reader = SequenceReader::Open(take);
    const bool valid = reader.ok() && (*reader)->Check({.deep = true}).ok();
    const int64_t count = reader.ok() ? (*reader)->info().frame_count : -1;
    char line[256];
    std::snprintf(line, sizeof line, "%lld %.3f %.0f %lld %d %lld\n", static_cast<long long>(acks.load()), stop_ms,
                  max_submit_us, static_cast<long long>(live_sets), valid ? 1 : 0, static_cast<long long>(count));
    report(line + err.message());
  }
  ::close(fds[1]);
  std::string out;
  char buf[4096];
  ssize_t n;
  while ((n = ::read(fds[0], buf, sizeof buf)) > 0) out.append(buf, static_cast<size_t>(n));
  ::close(fds[0]);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  std::error_code ec;
  fs::remove("/tmp/holocap-diskfull-" + std::to_string(pid), ec);  // the (unmounted) mount point
  std::istringstream in(out);
  int64_t acks = -1, live = -1, valid = 0, count = -2;
  double stop_ms = -1, max_submit_us = -1;
  in >> acks >> stop_ms >> max_submit_us >> live >> valid >> count;
  ASSERT_TRUE(in) << out;
  std::string error;
  std::getline(in, error);
  std::getline(in, error);
  std::printf("disk full: %lld sets acknowledged on a 1 MiB tmpfs, stopped <= %.3f ms after the last one, sequence "
              "valid=%lld with %lld frames, max Submit %.0f us, %lld live sets; error: %s\n",
              static_cast<long long>(acks), stop_ms, static_cast<long long>(valid), static_cast<long long>(count),
              max_submit_us, static_cast<long long>(live), error.c_str());
  EXPECT_GE(stop_ms, 0.0);
  EXPECT_LT(stop_ms, 1000.0);
  EXPECT_GT(acks, 10);
  EXPECT_EQ(valid, 1);
  EXPECT_EQ(count, acks);
  EXPECT_THAT(error, HasSubstr("/take/"));
  EXPECT_THAT(error, HasSubstr("No space left on device"));
  EXPECT_LT(max_submit_us, 20000);
  EXPECT_GT(live, acks);
}

TEST(SequenceIndexTest, RebuildDropsPartialRowsAndStrayFilesAndRebuildsWithoutCsv) {
  testing::ScratchDir dir;
  const calib::Rig rig = testing_support::SmallRig();
  {
    ASSERT_OK_AND_ASSIGN(auto rec, Recorder::Create(dir / "take", {.name = "idx", .fps = 25}, rig));
    for (int64_t f = 0; f < 6; ++f) ASSERT_TRUE(rec->Submit(TestSet(rig, f)));
    ASSERT_OK(rec->Close());
  }
  const fs::path take = dir / "take";
  // A crash after frame 6's images but before its row, and in the middle of a row.
  fs::copy_file(take / "bar0/depth/000000.png", take / "bar0/depth/000006.png");
  fs::copy_file(take / "bar0/depth/000000.png", take / "bar0/depth/000007.png.tmp");
  { std::ofstream(take / "frames.csv", std::ios::app) << "6,1200000000,12"; }
  EXPECT_FALSE(SequenceReader::Open(take).ok());
  ASSERT_OK_AND_ASSIGN(RebuildIndexReport r, RebuildSequenceIndex(take));
  EXPECT_TRUE(r.partial_row);
  EXPECT_EQ(r.rows_kept, 6);
  EXPECT_EQ(r.stray_files_removed, 1);
  EXPECT_EQ(r.temp_files_removed, 1);
  ASSERT_OK_AND_ASSIGN(auto reader, SequenceReader::Open(take));
  EXPECT_TRUE(reader->Check({.deep = true}).ok());
  EXPECT_EQ(reader->info().fps, 25);
  for (int64_t f = 0; f < 6; ++f) ExpectSetMatches(*reader, f);

  // A row whose image is gone ends the table there.
  fs::remove(take / "bar1/depth/000004.png");
  ASSERT_OK_AND_ASSIGN(RebuildIndexReport r2, RebuildSequenceIndex(take));
  EXPECT_EQ(r2.rows_kept, 4);
  EXPECT_THAT(r2.notes[0], HasSubstr("000004.png, which is missing"));

  // Without frames.csv: rows from the depth files, stamps from fps.
  fs::remove(take / "frames.csv");
  ASSERT_OK_AND_ASSIGN(RebuildIndexReport r3, RebuildSequenceIndex(take));
  EXPECT_TRUE(r3.from_files);
  EXPECT_EQ(r3.rows_kept, 4);
  ASSERT_OK_AND_ASSIGN(auto reader3, SequenceReader::Open(take));
  EXPECT_TRUE(reader3->Check({}).ok());
  EXPECT_EQ(reader3->rows()[3].time_ns, 3 * 40'000'000);
  EXPECT_FALSE(reader3->rows()[3].sensor_stamp_ns[1].has_value());  // frame 3 dropped sensor 1
}

}  // namespace
}  // namespace holocap::capture
