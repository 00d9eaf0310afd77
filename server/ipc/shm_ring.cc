#include "server/ipc/shm_ring.h"

#include <fmt/format.h>
#include <linux/futex.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/interprocess/mapped_region.hpp>
#include <boost/interprocess/shared_memory_object.hpp>
#include <climits>
#include <cstddef>
#include <cstring>
#include <ctime>
#include <new>

namespace holocap::server::ipc {

namespace bip = boost::interprocess;

// "HCRING01" little-endian; written last by Create, so a half-made segment never matches.
constexpr uint64_t kMagic = 0x3130474e'49524348ull;  // the bytes "HCRING01" (docs/ipc.md)
constexpr uint64_t kSlotHeaderBytes = 64;
constexpr uint64_t kAlign = 64;

static_assert(std::atomic<uint64_t>::is_always_lock_free, "the ring needs lock-free 64-bit atomics");
static_assert(std::atomic<uint32_t>::is_always_lock_free);
static_assert(std::atomic<int64_t>::is_always_lock_free);

struct alignas(64) SlotHeader {
  std::atomic<uint64_t> seq;    // 2n+1 while message n is written, 2n+2 once committed
  std::atomic<uint64_t> bytes;  // payload length of the message in the slot
};
static_assert(sizeof(SlotHeader) <= kSlotHeaderBytes);

struct alignas(64) ReaderRecord {
  std::atomic<int64_t> pid;
  std::atomic<uint64_t> heartbeat_ns;
  std::atomic<uint64_t> reads;
  std::atomic<uint64_t> skipped;
  std::atomic<uint64_t> torn_retries;
};

struct ShmRingLayout {
  std::atomic<uint64_t> magic;
  uint32_t version;
  uint32_t header_bytes;   // offset of slot 0
  uint64_t slot_bytes;     // payload capacity
  uint32_t slot_count;
  uint32_t slot_stride;    // bytes from one slot to the next (64-byte slot header + payload, 64-aligned)
  uint64_t total_bytes;
  alignas(64) std::atomic<uint64_t> write_index;  // messages committed
  std::atomic<uint64_t> producer_generation;
  std::atomic<int64_t> producer_pid;
  std::atomic<uint64_t> producer_heartbeat_ns;
  std::atomic<uint64_t> abandoned_writes;
  alignas(64) std::atomic<uint32_t> futex_word;  // bumped on each commit; readers FUTEX_WAIT on it
  alignas(64) ReaderRecord readers[kMaxRingReaders];
};

// The layout docs/ipc.md documents.
static_assert(offsetof(ShmRingLayout, slot_bytes) == 16 && offsetof(ShmRingLayout, total_bytes) == 32);
static_assert(offsetof(ShmRingLayout, write_index) == 64 && offsetof(ShmRingLayout, abandoned_writes) == 96);
static_assert(offsetof(ShmRingLayout, futex_word) == 128 && offsetof(ShmRingLayout, readers) == 192);
static_assert(sizeof(ReaderRecord) == 64 && sizeof(ShmRingLayout) <= 4096);

namespace {

uint64_t RoundUp(uint64_t v, uint64_t a) { return (v + a - 1) / a * a; }
uint64_t HeaderBytes() { return RoundUp(sizeof(ShmRingLayout), 4096); }

SlotHeader* Slot(ShmRingLayout* l, uint64_t n) {
  char* base = reinterpret_cast<char*>(l) + l->header_bytes;
  return reinterpret_cast<SlotHeader*>(base + (n % l->slot_count) * l->slot_stride);
}
char* Payload(SlotHeader* s) { return reinterpret_cast<char*>(s) + kSlotHeaderBytes; }

Status CheckName(const std::string& name) {
  if (name.empty() || name.size() > 200 ||
      !std::all_of(name.begin(), name.end(), [](char c) {
        return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' || c == '_' ||
               c == '-';
      }))
    return InvalidArgumentError(
        fmt::format("ring name '{}': use 1-200 characters of [A-Za-z0-9._-] (it becomes /dev/shm/NAME)", name));
  return OkStatus();
}

void FutexWakeAll(std::atomic<uint32_t>* word) {
  syscall(SYS_futex, reinterpret_cast<uint32_t*>(word), FUTEX_WAKE, INT_MAX, nullptr, nullptr, 0);
}

}  // namespace

struct ShmRing::Mapping {
  bip::shared_memory_object shm;
  bip::mapped_region region;
};

uint64_t MonotonicNowNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<uint64_t>(ts.tv_sec) * 1'000'000'000ull + static_cast<uint64_t>(ts.tv_nsec);
}

Status ShmRingOptions::Validate() const {
  if (slot_count < 2 || slot_count > 4096)
    return InvalidArgumentError(fmt::format("slot_count {}: use 2 to 4096 slots", slot_count));
  if (slot_bytes < 64 || slot_bytes > (1ull << 30))
    return InvalidArgumentError(fmt::format("slot_bytes {}: use 64 B to 1 GiB per slot", slot_bytes));
  if (RoundUp(slot_bytes + kSlotHeaderBytes, kAlign) * slot_count > (8ull << 30))
    return InvalidArgumentError(fmt::format("slot_bytes {} x slot_count {}: the ring would exceed 8 GiB; use fewer "
                                            "or smaller slots",
                                            slot_bytes, slot_count));
  return OkStatus();
}

ShmRing::ShmRing(std::string name, std::unique_ptr<Mapping> mapping)
    : name_(std::move(name)), mapping_(std::move(mapping)) {}
ShmRing::ShmRing(ShmRing&&) noexcept = default;
ShmRing& ShmRing::operator=(ShmRing&&) noexcept = default;
ShmRing::~ShmRing() = default;

ShmRingLayout* ShmRing::layout() const { return static_cast<ShmRingLayout*>(mapping_->region.get_address()); }
uint64_t ShmRing::slot_bytes() const { return layout()->slot_bytes; }
uint32_t ShmRing::slot_count() const { return layout()->slot_count; }

bool ShmRing::Remove(const std::string& name) { return bip::shared_memory_object::remove(name.c_str()); }

Result<ShmRing> ShmRing::Create(const std::string& name, const ShmRingOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(CheckName(name));
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  const uint64_t stride = RoundUp(options.slot_bytes + kSlotHeaderBytes, kAlign);
  const uint64_t total = HeaderBytes() + stride * options.slot_count;
  auto mapping = std::make_unique<Mapping>();
  try {
    bip::shared_memory_object::remove(name.c_str());
    mapping->shm = bip::shared_memory_object(bip::create_only, name.c_str(), bip::read_write);
    mapping->shm.truncate(static_cast<bip::offset_t>(total));
    mapping->region = bip::mapped_region(mapping->shm, bip::read_write);
  } catch (const bip::interprocess_exception& e) {
    return UnavailableError(fmt::format("ring '{}': cannot create a {} byte segment in /dev/shm: {} (free space in "
                                        "/dev/shm, or use fewer/smaller slots)",
                                        name, total, e.what()));
  }
  // ftruncate zero-fills; construct the atomics in place, then publish the magic last.
  auto* l = new (mapping->region.get_address()) ShmRingLayout{};
  l->version = kShmRingVersion;
  l->header_bytes = static_cast<uint32_t>(HeaderBytes());
  l->slot_bytes = options.slot_bytes;
  l->slot_count = options.slot_count;
  l->slot_stride = static_cast<uint32_t>(stride);
  l->total_bytes = total;
  for (uint32_t i = 0; i < options.slot_count; ++i) new (Slot(l, i)) SlotHeader{};
  l->magic.store(kMagic, std::memory_order_release);
  return ShmRing(name, std::move(mapping));
}

Result<ShmRing> ShmRing::Open(const std::string& name) {
  HOLOCAP_RETURN_IF_ERROR(CheckName(name));
  auto mapping = std::make_unique<Mapping>();
  try {
    mapping->shm = bip::shared_memory_object(bip::open_only, name.c_str(), bip::read_write);
    bip::offset_t size = 0;
    if (!mapping->shm.get_size(size) || static_cast<uint64_t>(size) < HeaderBytes())
      return DataLossError(fmt::format("ring '{}': segment of {} bytes is smaller than the {} byte header (not a "
                                       "holocap ring, or still being created)",
                                       name, static_cast<long long>(size), HeaderBytes()));
    mapping->region = bip::mapped_region(mapping->shm, bip::read_write);
  } catch (const bip::interprocess_exception& e) {
    return NotFoundError(fmt::format("ring '{}': cannot open /dev/shm/{}: {} (is the supervisor running? it "
                                     "creates the rings)",
                                     name, name, e.what()));
  }
  auto* l = static_cast<ShmRingLayout*>(mapping->region.get_address());
  if (l->magic.load(std::memory_order_acquire) != kMagic)
    return DataLossError(fmt::format("ring '{}': bad magic (not a holocap ring, or not initialised yet)", name));
  if (l->version != kShmRingVersion)
    return DataLossError(fmt::format("ring '{}': version {} but this build reads version {} (restart every process "
                                     "from one build)",
                                     name, l->version, kShmRingVersion));
  const uint64_t stride = RoundUp(l->slot_bytes + kSlotHeaderBytes, kAlign);
  if (l->header_bytes != HeaderBytes() || l->slot_stride != stride || l->slot_count < 2 ||
      l->total_bytes != HeaderBytes() + stride * l->slot_count || mapping->region.get_size() < l->total_bytes)
    return DataLossError(fmt::format("ring '{}': inconsistent header (slots {}, slot_bytes {}, size {} of {})", name,
                                     l->slot_count, l->slot_bytes, mapping->region.get_size(), l->total_bytes));
  return ShmRing(name, std::move(mapping));
}

ShmRingSnapshot ShmRing::Snapshot() const {
  const ShmRingLayout* l = layout();
  ShmRingSnapshot s;
  s.write_index = l->write_index.load(std::memory_order_acquire);
  s.producer_generation = l->producer_generation.load(std::memory_order_acquire);
  s.producer_pid = l->producer_pid.load(std::memory_order_acquire);
  s.producer_heartbeat_ns = l->producer_heartbeat_ns.load(std::memory_order_acquire);
  s.abandoned_writes = l->abandoned_writes.load(std::memory_order_relaxed);
  for (int i = 0; i < kMaxRingReaders; ++i) {
    const ReaderRecord& r = l->readers[i];
    s.readers[i].pid = r.pid.load(std::memory_order_acquire);
    s.readers[i].heartbeat_ns = r.heartbeat_ns.load(std::memory_order_acquire);
    s.readers[i].reads = r.reads.load(std::memory_order_relaxed);
    s.readers[i].skipped = r.skipped.load(std::memory_order_relaxed);
    s.readers[i].torn_retries = r.torn_retries.load(std::memory_order_relaxed);
  }
  return s;
}

// ---- producer ----

Result<ShmRingProducer> ShmRingProducer::Attach(const std::string& name) {
  HOLOCAP_ASSIGN_OR_RETURN(ShmRing ring, ShmRing::Open(name));
  ShmRingProducer p(std::move(ring));
  ShmRingLayout* l = p.ring_.layout();
  uint64_t w = l->write_index.load(std::memory_order_acquire);
  // A producer killed between committing slot w and advancing write_index: w is committed.
  while (Slot(l, w)->seq.load(std::memory_order_acquire) == 2 * w + 2) ++w;
  if (Slot(l, w)->seq.load(std::memory_order_acquire) == 2 * w + 1)
    l->abandoned_writes.fetch_add(1, std::memory_order_relaxed);  // killed mid-write: rewritten below
  l->write_index.store(w, std::memory_order_release);
  p.next_index_ = w;
  p.generation_ = l->producer_generation.fetch_add(1, std::memory_order_acq_rel) + 1;
  l->producer_pid.store(getpid(), std::memory_order_release);
  p.Heartbeat();
  return p;
}

void ShmRingProducer::Heartbeat() {
  ring_.layout()->producer_heartbeat_ns.store(MonotonicNowNs(), std::memory_order_release);
}

Status ShmRingProducer::Write(std::string_view payload) {
  ShmRingLayout* l = ring_.layout();
  if (payload.size() > l->slot_bytes)
    return InvalidArgumentError(fmt::format("ring '{}': message of {} bytes exceeds the slot capacity of {} bytes "
                                            "(raise the ring's slot_bytes, or lower the mesh size)",
                                            ring_.name(), payload.size(), l->slot_bytes));
  const uint64_t n = next_index_;
  SlotHeader* s = Slot(l, n);
  s->seq.store(2 * n + 1, std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_release);
  s->bytes.store(payload.size(), std::memory_order_relaxed);
  const size_t half = payload.size() / 2;
  std::memcpy(Payload(s), payload.data(), half);
  if (mid_write_hook_) mid_write_hook_();
  std::memcpy(Payload(s) + half, payload.data() + half, payload.size() - half);
  s->seq.store(2 * n + 2, std::memory_order_release);
  l->write_index.store(n + 1, std::memory_order_release);
  next_index_ = n + 1;
  Heartbeat();
  l->futex_word.fetch_add(1, std::memory_order_release);
  FutexWakeAll(&l->futex_word);
  return OkStatus();
}

// ---- reader ----

Result<ShmRingReader> ShmRingReader::Attach(const std::string& name, int reader_slot) {
  if (reader_slot < -1 || reader_slot >= kMaxRingReaders)
    return InvalidArgumentError(
        fmt::format("reader_slot {}: use -1 (anonymous) or 0 to {}", reader_slot, kMaxRingReaders - 1));
  HOLOCAP_ASSIGN_OR_RETURN(ShmRing ring, ShmRing::Open(name));
  ShmRingReader r(std::move(ring), reader_slot);
  const uint64_t w = r.ring_.layout()->write_index.load(std::memory_order_acquire);
  r.next_ = w > 0 ? w - 1 : 0;  // the newest committed message is still unread
  if (reader_slot >= 0) {
    ReaderRecord& rec = r.ring_.layout()->readers[reader_slot];
    rec.reads.store(0, std::memory_order_relaxed);
    rec.skipped.store(0, std::memory_order_relaxed);
    rec.torn_retries.store(0, std::memory_order_relaxed);
    rec.pid.store(getpid(), std::memory_order_release);
  }
  r.Heartbeat();
  return r;
}

void ShmRingReader::Heartbeat() {
  if (slot_ < 0) return;
  ring_.layout()->readers[slot_].heartbeat_ns.store(MonotonicNowNs(), std::memory_order_release);
}

void ShmRingReader::Publish() {
  if (slot_ < 0) return;
  ReaderRecord& rec = ring_.layout()->readers[slot_];
  rec.reads.store(reads_, std::memory_order_relaxed);
  rec.skipped.store(skipped_, std::memory_order_relaxed);
  rec.torn_retries.store(torn_retries_, std::memory_order_relaxed);
  Heartbeat();
}

int ShmRingReader::TryRead(uint64_t n, std::string* payload) {
  ShmRingLayout* l = ring_.layout();
  SlotHeader* s = Slot(l, n);
  const uint64_t s1 = s->seq.load(std::memory_order_acquire);
  if (s1 < 2 * n + 2) return 0;   // not committed yet (2n+1: being written)
  if (s1 > 2 * n + 2) return -1;  // overwritten by a later message
  const uint64_t len = std::min<uint64_t>(s->bytes.load(std::memory_order_relaxed), l->slot_bytes);
  payload->resize(len);
  std::memcpy(payload->data(), Payload(s), len);
  if (mid_read_hook_) mid_read_hook_();
  std::atomic_thread_fence(std::memory_order_acquire);
  if (s->seq.load(std::memory_order_relaxed) != s1) {
    ++torn_retries_;  // the producer lapped us during the copy: discard it
    return -1;
  }
  return 1;
}

bool ShmRingReader::ReadNext(std::string* payload, uint64_t* index) {
  ShmRingLayout* l = ring_.layout();
  const uint64_t count = l->slot_count;
  for (;;) {
    const uint64_t w = l->write_index.load(std::memory_order_acquire);
    if (w > count && next_ < w - count) {  // overwritten for sure
      skipped_ += w - count - next_;
      next_ = w - count;
    }
    const int r = TryRead(next_, payload);
    if (r == 1) {
      if (index) *index = next_;
      ++next_;
      ++reads_;
      Publish();
      return true;
    }
    if (r == 0) {
      Publish();
      return false;
    }
    // Overwritten (or torn) before we got it: skip to the oldest slot that can still be intact.
    const uint64_t w2 = l->write_index.load(std::memory_order_acquire);
    const uint64_t first = std::max(next_ + 1, w2 > count ? w2 - count + 1 : 0);
    skipped_ += first - next_;
    next_ = first;
  }
}

bool ShmRingReader::ReadLatest(std::string* payload, uint64_t* index) {
  ShmRingLayout* l = ring_.layout();
  for (int attempt = 0; attempt < 8; ++attempt) {
    const uint64_t w = l->write_index.load(std::memory_order_acquire);
    if (w == 0 || w - 1 < next_) {
      Publish();
      return false;
    }
    const uint64_t n = w - 1;
    if (TryRead(n, payload) == 1) {
      skipped_ += n - next_;
      next_ = n + 1;
      ++reads_;
      if (index) *index = n;
      Publish();
      return true;
    }
  }
  Publish();
  return false;  // lapped 8 times in a row: the caller tries again later
}

bool ShmRingReader::WaitForNewer(std::chrono::milliseconds timeout) {
  ShmRingLayout* l = ring_.layout();
  const uint32_t word = l->futex_word.load(std::memory_order_acquire);
  if (l->write_index.load(std::memory_order_acquire) > next_) return true;
  timespec ts{};
  ts.tv_sec = timeout.count() / 1000;
  ts.tv_nsec = (timeout.count() % 1000) * 1'000'000;
  syscall(SYS_futex, reinterpret_cast<uint32_t*>(&l->futex_word), FUTEX_WAIT, word, &ts, nullptr, 0);
  return l->write_index.load(std::memory_order_acquire) > next_;
}

}  // namespace holocap::server::ipc
