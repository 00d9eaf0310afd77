// The crash-safe recorder: writes frame sets as a v1 sequence (docs/sequence-format.md) on its own
// thread, behind a bounded queue, so live processing never waits for the disk.
//
// Per frame set n (reliability.md §3):
//   1. every image is encoded (PNG level 1; JPEG colour optional) and written as <file>.tmp,
//      then renamed into place;
//   2. frames.csv gets the row "n,time_ns,<stamps>" in one append-only write();
//   3. sequence.yaml is rewritten (tmp + rename) with frame_count = n + 1;
//   4. the set is acknowledged (acknowledged() and the ack callback).
// So a row implies its files, and an acknowledged set survives a kill -9 of the recorder (its
// bytes are in the kernel). A crash between 2 and 3 leaves frame_count one behind frames.csv, and
// unacknowledged images may be left without a row: RebuildSequenceIndex (sequence_index.h,
// `holocap sequence rebuild-index`) repairs both. For power loss, syncfs() runs every
// `sync_interval_ms` (group commit); a failed sync stops the recording and is never retried.
//
// Errors (disk full, EIO, or free space under `min_free_bytes`) stop the recording at once: the
// half-written set's files are removed, frames.csv and sequence.yaml stay consistent (a valid
// sequence of the acknowledged sets), error() names the path and errno's text, and Submit()
// returns false from then on while the caller keeps streaming.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>

#include "calib/rig.h"
#include "capture/frame.h"
#include "capture/sequence.h"
#include "core/status.h"

namespace holocap::capture {

struct RecorderOptions {
  size_t queue_sets = 64;         // bounded queue (about 2 s at 30 fps); a full queue drops the new set
  int64_t sync_interval_ms = 250; // syncfs() period; 0: never (crash safety only, no power safety)
  int64_t min_free_bytes = 0;     // stop when the filesystem has less free space (0: only on ENOSPC)
  bool color_jpeg = false;        // colour as JPEG quality 90 instead of PNG
  bool overwrite = false;         // allow a non-empty folder
};

struct RecorderStats {
  int64_t submitted = 0;
  int64_t acknowledged = 0;       // frame sets on disk (frames.csv rows)
  int64_t dropped_queue_full = 0;
  int64_t dropped_stopped = 0;    // submitted after the recorder stopped
  int64_t bytes_written = 0;
  int64_t syncs = 0;
  size_t queue_depth = 0;
  bool stopped = false;
};

class Recorder {
 public:
  // Creates the layout (rig.yaml, frames.csv header, sequence.yaml with 0 frames) and starts the
  // writer thread. Errors as SequenceWriter::Create.
  static Result<std::unique_ptr<Recorder>> Create(const std::filesystem::path& dir, const SequenceInfo& info,
                                                  const calib::Rig& rig, const RecorderOptions& options = {});
  ~Recorder();

  // Queues a frame set; never blocks on the disk. The recorder numbers sets itself (0, 1, 2, ...
  // in submission order; set.index is ignored). False when the queue is full or the recorder
  // has stopped (both counted).
  bool Submit(FrameSet set);
  // Called on the writer thread after set `frame` is acknowledged.
  void set_ack_callback(std::function<void(int64_t frame)> callback);
  // Writes what is queued, syncs, stops the thread. Returns the first error, if any.
  Status Close();

  RecorderStats stats() const;
  // The error that stopped the recording (OK while it runs).
  Status error() const;
  const std::filesystem::path& dir() const { return dir_; }

 private:
  Recorder() = default;
  void Run();
  Status WriteSet(const FrameSet& set, int64_t frame);
  Status WriteSequenceYaml(int64_t frames);
  Status Sync();
  void Fail(Status status);

  std::filesystem::path dir_;
  SequenceInfo info_;
  calib::Rig rig_;
  RecorderOptions options_;
  int csv_fd_ = -1;
  int dir_fd_ = -1;
  int64_t csv_size_ = 0;

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<FrameSet> queue_;
  bool closing_ = false;
  bool stopped_ = false;
  Status error_;
  RecorderStats stats_;
  std::function<void(int64_t)> ack_;
  std::thread thread_;
};

}  // namespace holocap::capture
