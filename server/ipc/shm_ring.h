// A fixed-slot ring in a POSIX shared-memory segment (Boost.Interprocess shared_memory_object +
// mapped_region), one producer and any number of readers, with no lock anywhere: a peer killed
// mid-write (kill -9) cannot wedge anyone (reliability.md §4, the iceoryx lesson). Layout and
// policies: docs/ipc.md.
//
// - Each message gets a ring index n = 0, 1, 2, … and goes into slot n % slot_count. The slot's
//   sequence word is a seqlock: 2n+1 while message n is being written, 2n+2 once committed.
// - Drop policy: the producer never waits; it overwrites the oldest slot. A reader that falls
//   behind skips what was overwritten and counts it (ShmRingReader::skipped()).
// - A reader copies a slot out and re-checks its sequence word; a changed word means the copy
//   may be torn, so it is discarded (counted in torn_retries()) and never returned.
// - The header holds a producer heartbeat (CLOCK_MONOTONIC ns), the producer pid and a producer
//   generation bumped each time a producer attaches, plus kMaxRingReaders reader records
//   (heartbeat, pid, reads, skipped) that a supervisor can watch.
// - A restarted producer resumes at the first index not committed: a slot left odd by a dead
//   producer is simply rewritten.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(ShmRing ring, ShmRing::Create("holocap-meshes", {.slot_bytes = 4 << 20}));
//   HOLOCAP_ASSIGN_OR_RETURN(ShmRingProducer producer, ShmRingProducer::Attach("holocap-meshes"));
//   HOLOCAP_RETURN_IF_ERROR(producer.Write(bytes));
//   HOLOCAP_ASSIGN_OR_RETURN(ShmRingReader reader, ShmRingReader::Attach("holocap-meshes", 0));
//   std::string message;
//   if (reader.ReadLatest(&message)) ...
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>

#include "core/status.h"

namespace holocap::server::ipc {

inline constexpr uint32_t kShmRingVersion = 1;
inline constexpr int kMaxRingReaders = 8;

struct ShmRingOptions {
  uint64_t slot_bytes = 4 << 20;  // payload capacity of one slot
  uint32_t slot_count = 8;        // >= 2

  // kInvalidArgument naming the field.
  Status Validate() const;
};

// What a supervisor or test sees of a ring (a snapshot of the header).
struct ShmRingSnapshot {
  uint64_t write_index = 0;          // messages committed so far
  uint64_t producer_generation = 0;  // producers attached so far
  int64_t producer_pid = 0;
  uint64_t producer_heartbeat_ns = 0;  // CLOCK_MONOTONIC
  uint64_t abandoned_writes = 0;     // slots found mid-write when a producer attached
  struct Reader {
    int64_t pid = 0;                 // 0: never used
    uint64_t heartbeat_ns = 0;
    uint64_t reads = 0, skipped = 0, torn_retries = 0;
  } readers[kMaxRingReaders];
};

struct ShmRingLayout;  // the mapped header (shm_ring.cc)

// The mapping of one ring segment. Movable, not copyable; unmapping does not remove the segment.
class ShmRing {
 public:
  // Removes any segment of that name and creates a fresh, zeroed one. `name`: [A-Za-z0-9._-]+,
  // at most 200 characters. kInvalidArgument for a bad name or options, kUnavailable when the
  // segment cannot be created (/dev/shm full or not writable).
  static Result<ShmRing> Create(const std::string& name, const ShmRingOptions& options);
  // Maps an existing, initialised segment. kNotFound when there is none, kDataLoss when its magic,
  // version or size do not match (not a holocap ring, or a different build).
  static Result<ShmRing> Open(const std::string& name);
  // Removes the segment's name (mappings stay valid). True when one was removed.
  static bool Remove(const std::string& name);

  ShmRing(ShmRing&&) noexcept;
  ShmRing& operator=(ShmRing&&) noexcept;
  ~ShmRing();

  const std::string& name() const { return name_; }
  uint64_t slot_bytes() const;
  uint32_t slot_count() const;
  ShmRingSnapshot Snapshot() const;

  struct Mapping;

 private:
  friend class ShmRingProducer;
  friend class ShmRingReader;
  ShmRing(std::string name, std::unique_ptr<Mapping> mapping);
  ShmRingLayout* layout() const;
  std::string name_;
  std::unique_ptr<Mapping> mapping_;
};

// CLOCK_MONOTONIC in ns (the heartbeat clock; the same in every process).
uint64_t MonotonicNowNs();

// The single producer of a ring. Running two producers on one ring at once is a caller bug.
class ShmRingProducer {
 public:
  // Opens `name`, bumps the generation, records this pid and resumes after the last committed
  // message. Errors as ShmRing::Open.
  static Result<ShmRingProducer> Attach(const std::string& name);

  // Commits `payload` as the next message (overwriting the oldest slot) and wakes waiting
  // readers; also a heartbeat. kInvalidArgument naming both sizes when it exceeds slot_bytes.
  Status Write(std::string_view payload);
  // Stamps the heartbeat without writing.
  void Heartbeat();
  // The ring index the next Write will get.
  uint64_t next_index() const { return next_index_; }
  uint64_t generation() const { return generation_; }
  const ShmRing& ring() const { return ring_; }

  // Test hook: called inside Write after the slot is marked odd and half the payload is copied.
  void set_mid_write_hook_for_testing(std::function<void()> hook) { mid_write_hook_ = std::move(hook); }

 private:
  explicit ShmRingProducer(ShmRing ring) : ring_(std::move(ring)) {}
  ShmRing ring_;
  uint64_t next_index_ = 0;
  uint64_t generation_ = 0;
  std::function<void()> mid_write_hook_;
};

// One reader's cursor. `reader_slot` in [0, kMaxRingReaders) publishes this reader's heartbeat
// and counters in the header for a supervisor; -1 reads without publishing (tests, tools).
class ShmRingReader {
 public:
  // Starts at the newest committed message (ReadNext returns what comes after it).
  static Result<ShmRingReader> Attach(const std::string& name, int reader_slot);

  // The next message after the last one returned. False when there is none yet. A message
  // overwritten before it was read is skipped and counted. `index` receives the ring index.
  bool ReadNext(std::string* payload, uint64_t* index = nullptr);
  // The newest committed message, if newer than the last one returned; skipped ones are counted.
  bool ReadLatest(std::string* payload, uint64_t* index = nullptr);
  // Waits up to `timeout` for a message newer than the last returned (futex on the segment, so
  // a dead producer cannot block it past the timeout). True when one may be there.
  bool WaitForNewer(std::chrono::milliseconds timeout);
  // Stamps this reader's heartbeat (no-op for reader_slot -1).
  void Heartbeat();

  uint64_t reads() const { return reads_; }
  uint64_t skipped() const { return skipped_; }            // overwritten before read (drop policy)
  uint64_t torn_retries() const { return torn_retries_; }  // copies discarded for a changed sequence
  const ShmRing& ring() const { return ring_; }

  // Test hook: called inside a read after the slot is copied, before its sequence is re-checked.
  void set_mid_read_hook_for_testing(std::function<void()> hook) { mid_read_hook_ = std::move(hook); }

 private:
  ShmRingReader(ShmRing ring, int slot) : ring_(std::move(ring)), slot_(slot) {}
  // Copies message `n` out. 1: ok; 0: not committed yet; -1: overwritten (or torn) already.
  int TryRead(uint64_t n, std::string* payload);
  void Publish();
  ShmRing ring_;
  int slot_ = -1;
  uint64_t next_ = 0;  // the first index not yet returned or skipped
  uint64_t reads_ = 0, skipped_ = 0, torn_retries_ = 0;
  std::function<void()> mid_read_hook_;
};

}  // namespace holocap::server::ipc
