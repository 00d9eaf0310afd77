// What the dataset importers (TUM RGB-D, 7-Scenes) share: options, the summary they return, and
// small parsing helpers for whitespace-separated number files.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/status.h"

namespace holocap::capture {

struct ImportOptions {
  std::filesystem::path in_dir;   // the dataset folder
  std::filesystem::path out_dir;  // the holocap sequence to write (must be empty or absent)
  std::string name;               // sequence name; empty: the input folder's name
  int64_t max_frames = -1;        // import at most this many frames (from the first); -1: all
  bool overwrite = false;         // allow a non-empty out_dir
};

struct ImportSummary {
  int64_t source_frames = 0;     // frames found in the dataset
  int64_t frames_written = 0;    // frame sets in the written sequence
  int64_t skipped_unmatched = 0; // TUM: depth images without a colour image within 20 ms
  int64_t skipped_no_pose = 0;   // TUM: frames without a ground-truth pose within 20 ms
  int64_t invalid_depth_pixels = 0;  // 7-Scenes: 65535 ("invalid") pixels set to 0 (no data)
  bool trajectory = false;       // groundtruth/trajectory.txt written
  std::string intrinsics_source; // where K came from
};

namespace internal {

// All whitespace-separated numbers of a text file (lines starting with '#' skipped).
// kNotFound: missing file; kInvalidArgument naming the line and the token that is not a number.
Result<std::vector<double>> ReadNumberFile(const std::filesystem::path& path);

}  // namespace internal
}  // namespace holocap::capture
