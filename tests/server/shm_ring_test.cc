// The shared-memory ring (server/ipc/shm_ring.h): exact round trips, the overwrite-oldest drop
// policy counted exactly, a producer process killed with SIGKILL inside a write (the ring stays
// readable and the next producer resumes), and a threaded stress test in which no torn copy is
// ever returned (every payload carries its own checksum).
#include "server/ipc/shm_ring.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <random>
#include <thread>
#include <vector>

#include "server/ipc/mesh_message.h"
#include "support/test_env.h"

namespace holocap::server::ipc {
namespace {

using ::testing::HasSubstr;
using namespace std::chrono_literals;

// A uniquely named ring, removed at the end of the test.
class RingName {
 public:
  RingName() {
    static int counter = 0;
    name_ = "holocap-test-" + std::to_string(getpid()) + "-" + std::to_string(counter++);
  }
  ~RingName() { ShmRing::Remove(name_); }
  const std::string& operator*() const { return name_; }

 private:
  std::string name_;
};

std::string RandomBytes(std::mt19937* rng, size_t n) {
  std::string s(n, '\0');
  for (char& c : s) c = static_cast<char>((*rng)() & 0xff);
  return s;
}

TEST(ShmRingTest, RoundTripsExactBytesInOrder) {
  RingName name;
  ASSERT_OK_AND_ASSIGN(ShmRing ring, ShmRing::Create(*name, {.slot_bytes = 1000, .slot_count = 4}));
  ASSERT_OK_AND_ASSIGN(ShmRingProducer producer, ShmRingProducer::Attach(*name));
  ASSERT_OK_AND_ASSIGN(ShmRingReader reader, ShmRingReader::Attach(*name, 0));
  std::mt19937 rng(1);
  std::string got;
  uint64_t index = 99;
  EXPECT_FALSE(reader.ReadNext(&got, &index));  // empty ring
  for (size_t size : {0, 1, 7, 500, 999, 1000, 64, 333}) {
    const std::string sent = RandomBytes(&rng, size);
    const uint64_t expected_index = producer.next_index();
    ASSERT_OK(producer.Write(sent));
    ASSERT_TRUE(reader.ReadNext(&got, &index)) << size;
    EXPECT_EQ(got, sent);
    EXPECT_EQ(index, expected_index);
    EXPECT_FALSE(reader.ReadNext(&got));
  }
  EXPECT_EQ(reader.reads(), 8u);
  EXPECT_EQ(reader.skipped(), 0u);
  const ShmRingSnapshot snap = ring.Snapshot();
  EXPECT_EQ(snap.write_index, 8u);
  EXPECT_EQ(snap.producer_generation, 1u);
  EXPECT_EQ(snap.producer_pid, getpid());
  EXPECT_EQ(snap.readers[0].reads, 8u);
  EXPECT_EQ(snap.readers[0].pid, getpid());
  EXPECT_GT(snap.readers[0].heartbeat_ns, 0u);
}

TEST(ShmRingTest, OversizedPayloadNamesBothSizes) {
  RingName name;
  ASSERT_OK_AND_ASSIGN(ShmRing ring, ShmRing::Create(*name, {.slot_bytes = 256, .slot_count = 2}));
  ASSERT_OK_AND_ASSIGN(ShmRingProducer producer, ShmRingProducer::Attach(*name));
  const Status s = producer.Write(std::string(257, 'x'));
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("257 bytes"));
  EXPECT_THAT(s.message(), HasSubstr("256 bytes"));
  EXPECT_EQ(ring.Snapshot().write_index, 0u);  // nothing was committed
}

TEST(ShmRingTest, BadNamesOptionsAndMissingRingsAreErrors) {
  EXPECT_EQ(ShmRing::Create("a/b", {}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ShmRing::Create("ok-name", {.slot_bytes = 1024, .slot_count = 1}).status().code(),
            StatusCode::kInvalidArgument);
  const Result<ShmRing> missing = ShmRing::Open("holocap-test-no-such-ring");
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_THAT(missing.status().message(), HasSubstr("supervisor"));
  EXPECT_EQ(ShmRingReader::Attach("x", kMaxRingReaders).status().code(), StatusCode::kInvalidArgument);
}

TEST(ShmRingTest, SlowReaderCountsDropsExactly) {
  RingName name;
  ASSERT_OK_AND_ASSIGN(ShmRing ring, ShmRing::Create(*name, {.slot_bytes = 64, .slot_count = 8}));
  ASSERT_OK_AND_ASSIGN(ShmRingProducer producer, ShmRingProducer::Attach(*name));
  ASSERT_OK_AND_ASSIGN(ShmRingReader next_reader, ShmRingReader::Attach(*name, 1));
  ASSERT_OK_AND_ASSIGN(ShmRingReader latest_reader, ShmRingReader::Attach(*name, -1));
  for (int i = 0; i < 20; ++i) ASSERT_OK(producer.Write("m" + std::to_string(i)));
  // ReadNext: messages 0..11 were overwritten; 12..19 are read in order.
  std::string got;
  uint64_t index = 0;
  for (int i = 12; i < 20; ++i) {
    ASSERT_TRUE(next_reader.ReadNext(&got, &index));
    EXPECT_EQ(index, static_cast<uint64_t>(i));
    EXPECT_EQ(got, "m" + std::to_string(i));
  }
  EXPECT_FALSE(next_reader.ReadNext(&got));
  EXPECT_EQ(next_reader.skipped(), 12u);
  EXPECT_EQ(next_reader.reads(), 8u);
  EXPECT_EQ(ring.Snapshot().readers[1].skipped, 12u);
  // ReadLatest: the newest only; everything before it since the last read counts as skipped.
  ASSERT_TRUE(latest_reader.ReadLatest(&got, &index));
  EXPECT_EQ(index, 19u);
  EXPECT_EQ(got, "m19");
  EXPECT_EQ(latest_reader.skipped(), 19u);
  EXPECT_FALSE(latest_reader.ReadLatest(&got));
  for (int i = 20; i < 23; ++i) ASSERT_OK(producer.Write("m" + std::to_string(i)));
  ASSERT_TRUE(latest_reader.ReadLatest(&got, &index));
  EXPECT_EQ(index, 22u);
  EXPECT_EQ(latest_reader.skipped(), 21u);  // 20 and 21
  EXPECT_EQ(latest_reader.reads(), 2u);
}

TEST(ShmRingTest, WaitForNewerWakesOnWriteAndTimesOut) {
  RingName name;
  ASSERT_OK_AND_ASSIGN(ShmRing ring, ShmRing::Create(*name, {.slot_bytes = 64, .slot_count = 4}));
  ASSERT_OK_AND_ASSIGN(ShmRingProducer producer, ShmRingProducer::Attach(*name));
  ASSERT_OK_AND_ASSIGN(ShmRingReader reader, ShmRingReader::Attach(*name, -1));
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(reader.WaitForNewer(100ms));
  EXPECT_GE(std::chrono::steady_clock::now() - t0, 90ms);
  std::thread writer([&] {
    std::this_thread::sleep_for(50ms);
    ASSERT_OK(producer.Write("x"));
  });
  EXPECT_TRUE(reader.WaitForNewer(5000ms));
  writer.join();
  std::string got;
  EXPECT_TRUE(reader.ReadNext(&got));
  EXPECT_EQ(got, "x");
}

// A producer that laps the reader while it copies a slot: the copy is discarded (never returned),
// counted as torn, and the reader moves on to a slot that is still intact.
TEST(ShmRingTest, CopyOverwrittenDuringTheReadIsDiscarded) {
  RingName name;
  ASSERT_OK_AND_ASSIGN(ShmRing ring, ShmRing::Create(*name, {.slot_bytes = 64, .slot_count = 4}));
  ASSERT_OK_AND_ASSIGN(ShmRingProducer producer, ShmRingProducer::Attach(*name));
  ASSERT_OK_AND_ASSIGN(ShmRingReader reader, ShmRingReader::Attach(*name, -1));
  ASSERT_OK(producer.Write("m0"));
  bool lapped = false;
  reader.set_mid_read_hook_for_testing([&] {
    if (lapped) return;
    lapped = true;
    for (int i = 1; i <= 4; ++i) ASSERT_OK(producer.Write("m" + std::to_string(i)));  // m4 reuses m0's slot
  });
  std::string got;
  uint64_t index = 0;
  ASSERT_TRUE(reader.ReadNext(&got, &index));
  EXPECT_EQ(reader.torn_retries(), 1u);
  EXPECT_EQ(index, 2u);  // m0 was torn; m1 is the slot m5 would overwrite next, so the reader resumes at m2
  EXPECT_EQ(got, "m2");
  EXPECT_EQ(reader.skipped(), 2u);
  for (uint64_t i = 3; i <= 4; ++i) {
    ASSERT_TRUE(reader.ReadNext(&got, &index));
    EXPECT_EQ(got, "m" + std::to_string(i));
  }
  EXPECT_EQ(reader.reads() + reader.skipped(), 5u);
}

// A producer process SIGKILLed inside Write (after the slot is marked odd and half the payload is
// copied): readers never see the half-written slot, the committed messages stay readable, and the
// next producer bumps the generation and resumes at the abandoned index.
TEST(ShmRingTest, ProducerKilledMidWriteLeavesRingReadableAndNextProducerResumes) {
  RingName name;
  ASSERT_OK_AND_ASSIGN(ShmRing ring, ShmRing::Create(*name, {.slot_bytes = 4096, .slot_count = 4}));
  ASSERT_OK_AND_ASSIGN(ShmRingReader reader, ShmRingReader::Attach(*name, 0));
  for (int trial = 0; trial < 3; ++trial) {
    int pipe_fd[2];
    ASSERT_EQ(pipe(pipe_fd), 0);
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      close(pipe_fd[0]);
      Result<ShmRingProducer> p = ShmRingProducer::Attach(*name);
      if (!p.ok()) _exit(3);
      for (int i = 0; i < 2; ++i)
        if (!p->Write(std::string(3000, static_cast<char>('a' + i))).ok()) _exit(4);
      p->set_mid_write_hook_for_testing([&] {
        const char c = 'w';
        if (write(pipe_fd[1], &c, 1) != 1) _exit(5);
        for (;;) pause();  // killed here
      });
      (void)p->Write(std::string(3000, 'Z'));
      _exit(6);
    }
    close(pipe_fd[1]);
    char c = 0;
    ASSERT_EQ(read(pipe_fd[0], &c, 1), 1) << "the child never reached the mid-write hook";
    close(pipe_fd[0]);
    const uint64_t abandoned_index = ring.Snapshot().write_index;
    ASSERT_EQ(kill(child, SIGKILL), 0);
    int status = 0;
    ASSERT_EQ(waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << status;

    // The two committed messages read back; the half-written third is never returned.
    std::string got;
    uint64_t index = 0;
    for (int i = 0; i < 2; ++i) {
      ASSERT_TRUE(reader.ReadNext(&got, &index)) << "trial " << trial << " message " << i;
      EXPECT_EQ(got, std::string(3000, static_cast<char>('a' + i)));
    }
    EXPECT_EQ(index + 1, abandoned_index);
    EXPECT_FALSE(reader.ReadNext(&got)) << "a torn slot was returned";
    EXPECT_FALSE(reader.ReadLatest(&got) && got.find('Z') != std::string::npos);

    // The next producer resumes at the abandoned index.
    ASSERT_OK_AND_ASSIGN(ShmRingProducer next, ShmRingProducer::Attach(*name));
    EXPECT_EQ(next.next_index(), abandoned_index);
    EXPECT_EQ(next.generation(), static_cast<uint64_t>(2 * trial + 2));
    ASSERT_OK(next.Write("resumed"));
    ASSERT_TRUE(reader.ReadNext(&got, &index));
    EXPECT_EQ(got, "resumed");
    EXPECT_EQ(index, abandoned_index);
    EXPECT_EQ(ring.Snapshot().abandoned_writes, static_cast<uint64_t>(trial + 1));
    EXPECT_EQ(reader.skipped(), 0u);
  }
}

// Payload: [index u64][seed u32][len u32][bytes …][checksum u64 over everything before it].
std::string StressPayload(uint64_t index, std::mt19937* rng) {
  const uint32_t len = (*rng)() % 3000;
  std::string s(16 + len + 8, '\0');
  std::memcpy(s.data(), &index, 8);
  const uint32_t seed = (*rng)();
  std::memcpy(s.data() + 8, &seed, 4);
  std::memcpy(s.data() + 12, &len, 4);
  for (uint32_t i = 0; i < len; ++i) s[16 + i] = static_cast<char>((seed >> (8 * (i % 4))) + i * 131u);
  uint64_t sum = 1469598103934665603ull;  // FNV-1a
  for (size_t i = 0; i < 16 + len; ++i) sum = (sum ^ static_cast<uint8_t>(s[i])) * 1099511628211ull;
  std::memcpy(s.data() + 16 + len, &sum, 8);
  return s;
}

bool StressPayloadIntact(const std::string& s, uint64_t expected_index) {
  if (s.size() < 24) return false;
  uint64_t index;
  uint32_t len;
  std::memcpy(&index, s.data(), 8);
  std::memcpy(&len, s.data() + 12, 4);
  if (index != expected_index || s.size() != 16 + size_t{len} + 8) return false;
  uint64_t sum = 1469598103934665603ull, stored;
  for (size_t i = 0; i < 16 + len; ++i) sum = (sum ^ static_cast<uint8_t>(s[i])) * 1099511628211ull;
  std::memcpy(&stored, s.data() + 16 + len, 8);
  return sum == stored;
}

TEST(ShmRingTest, ThreadedStressNeverReturnsATornCopy) {
  constexpr int kRings = 2, kReadersPerRing = 3;
  constexpr uint64_t kMessages = 10000;
  std::vector<RingName> names(kRings);
  std::vector<ShmRing> rings;
  for (int r = 0; r < kRings; ++r) {
    ASSERT_OK_AND_ASSIGN(ShmRing ring, ShmRing::Create(*names[r], {.slot_bytes = 3100, .slot_count = 4}));
    rings.push_back(std::move(ring));
  }
  std::atomic<int> producers_done{0};
  std::atomic<uint64_t> bad{0}, out_of_order{0}, total_reads{0}, total_torn{0};
  // Readers attach before any write, so reads + skipped must account for every message.
  std::vector<ShmRingReader> readers;
  for (int r = 0; r < kRings; ++r)
    for (int k = 0; k < kReadersPerRing; ++k) {
      ASSERT_OK_AND_ASSIGN(ShmRingReader reader, ShmRingReader::Attach(*names[r], k));
      readers.push_back(std::move(reader));
    }
  std::vector<std::thread> threads;
  for (int r = 0; r < kRings; ++r) {
    for (int k = 0; k < kReadersPerRing; ++k) {
      threads.emplace_back([&, r, k] {
        ShmRingReader& reader = readers[r * kReadersPerRing + k];
        std::string got;
        uint64_t index = 0, last = 0;
        bool any = false;
        auto check = [&](bool ok) {
          if (!ok) {
            std::this_thread::yield();
            return;
          }
          if (!StressPayloadIntact(got, index)) ++bad;
          if (any && index <= last) ++out_of_order;
          any = true;
          last = index;
        };
        // Reader 0 takes every message it can, the others the newest only.
        auto read = [&] { return k == 0 ? reader.ReadNext(&got, &index) : reader.ReadLatest(&got, &index); };
        while (producers_done.load() < kRings) check(read());
        while (read()) check(true);
        total_reads += reader.reads();
        total_torn += reader.torn_retries();
        // Every index was either returned or counted as skipped.
        if (reader.reads() + reader.skipped() != kMessages) ++bad;
      });
    }
  }
  for (int r = 0; r < kRings; ++r) {
    threads.emplace_back([&, r] {
      std::mt19937 rng(42 + r);
      Result<ShmRingProducer> producer = ShmRingProducer::Attach(*names[r]);
      if (!producer.ok()) {
        ++bad;
        ++producers_done;
        return;
      }
      for (uint64_t i = 0; i < kMessages; ++i) {
        if (!producer->Write(StressPayload(i, &rng)).ok()) ++bad;
        if (i % 4 == 0) std::this_thread::yield();  // let the readers in now and then
      }
      ++producers_done;
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(bad.load(), 0u);
  EXPECT_EQ(out_of_order.load(), 0u);
  EXPECT_GT(total_reads.load(), 0u);
  std::printf("stress: %llu messages x %d rings, %llu reads, %llu torn copies discarded\n",
              static_cast<unsigned long long>(kMessages), kRings, static_cast<unsigned long long>(total_reads.load()),
              static_cast<unsigned long long>(total_torn.load()));
}

TEST(MeshMessageTest, RoundTripsAndRejectsBadSizes) {
  MeshMessage m{.frame_id = 123456789012ull, .capture_time_ns = 987654321ull};
  m.mesh.bytes = std::string("\x01\x02\x00\xff", 4);
  m.mesh.points = 10;
  m.mesh.faces = 12;
  m.mesh.has_colors = true;
  m.texture = "jpeg";
  const std::string bytes = EncodeMeshMessage(m);
  EXPECT_EQ(bytes.size(), kMeshMessageHeaderBytes + 8);
  ASSERT_OK_AND_ASSIGN(MeshMessage back, DecodeMeshMessage(bytes));
  EXPECT_EQ(back.frame_id, m.frame_id);
  EXPECT_EQ(back.capture_time_ns, m.capture_time_ns);
  EXPECT_EQ(back.mesh.bytes, m.mesh.bytes);
  EXPECT_EQ(back.mesh.points, 10u);
  EXPECT_EQ(back.mesh.faces, 12u);
  EXPECT_TRUE(back.mesh.has_colors);
  EXPECT_FALSE(back.mesh.has_normals);
  EXPECT_EQ(back.texture, "jpeg");
  EXPECT_EQ(DecodeMeshMessage(bytes.substr(0, bytes.size() - 1)).status().code(), StatusCode::kDataLoss);
  EXPECT_EQ(DecodeMeshMessage(bytes.substr(0, 20)).status().code(), StatusCode::kDataLoss);
  std::string bad_magic = bytes;
  bad_magic[0] = 'X';
  EXPECT_EQ(DecodeMeshMessage(bad_magic).status().code(), StatusCode::kDataLoss);
}

}  // namespace
}  // namespace holocap::server::ipc
