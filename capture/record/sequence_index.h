// Rebuilds a sequence's index (frames.csv, sequence.yaml) from what is on disk, after a crash of
// the recorder or a hand edit (`holocap sequence rebuild-index SEQ`).
//
// With a readable frames.csv header, the rows are kept up to the first one that is partial (no
// final newline), malformed, out of order, or whose depth images are missing or empty; the rest
// are dropped. Without a usable frames.csv the table is rebuilt from the depth files alone: frame
// f is a row when any sensor has <sensor>/depth/f.png, stamps are f / fps (the real stamps are
// lost). Then image files of frames or cells without a row are removed (they belong to sets that
// were never acknowledged), as are leftover *.tmp files, and frames.csv and sequence.yaml
// (frame_count = rows) are rewritten atomically. rig.yaml must be valid.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/status.h"

namespace holocap::capture {

struct RebuildIndexOptions {
  double fps = 30.0;          // used when sequence.yaml is unreadable
  std::string name;           // used when sequence.yaml is unreadable (default: the folder's name)
  bool dry_run = false;       // report only
};

struct RebuildIndexReport {
  bool from_files = false;     // frames.csv was unusable: rebuilt from the depth files
  int64_t rows_before = 0;     // complete rows found in frames.csv
  int64_t rows_kept = 0;
  int64_t rows_dropped = 0;
  bool partial_row = false;    // a trailing row without its newline was dropped
  int64_t stray_files_removed = 0;
  int64_t temp_files_removed = 0;
  int64_t frame_count_before = -1;  // sequence.yaml's, -1 when unreadable
  std::vector<std::string> notes;   // one line per decision, naming files
};

Result<RebuildIndexReport> RebuildSequenceIndex(const std::filesystem::path& dir, const RebuildIndexOptions& options = {});

}  // namespace holocap::capture
