// Import of TUM RGB-D sequences into the holocap sequence format v1.
//
// Input: rgb.txt and depth.txt ("timestamp filename" lines, '#' comments), 16-bit depth PNGs
// scaled 5000 counts per metre (written with unit_m = 0.0002, counts unchanged), 8-bit RGB PNGs
// (copied byte for byte), optional groundtruth.txt (TUM lines). Depth and colour are paired like
// TUM's associate.py: every pair closer than 20 ms is a candidate, the closest pairs are taken
// first, each image is used once. With groundtruth.txt, each pair's depth stamp is associated the
// same way with a pose; frames without a pose are left out (counted in ImportSummary).
// Output: one sensor "kinect"; TUM's depth is registered to colour, so color_T_depth = identity
// and both use `intrinsics` (default: the ROS defaults fx = fy = 525, cx = 319.5, cy = 239.5
// that TUM's registered images use). frames.csv time_ns = the depth stamp; world_T_depth = the
// first frame's pose; groundtruth/trajectory.txt stamped with the depth stamps.
#pragma once

#include <array>

#include "capture/import/import_common.h"

namespace holocap::capture {

struct TumImportOptions : ImportOptions {
  std::array<double, 4> intrinsics = {525.0, 525.0, 319.5, 239.5};  // fx, fy, cx, cy in pixels
  double max_time_difference_s = 0.02;                               // associate.py's default
  double fps = 30.0;                                                 // nominal, for sequence.yaml
};

inline constexpr double kTumDepthUnitM = 1.0 / 5000.0;

// kNotFound naming a missing list or image; kInvalidArgument naming the file and line of a
// malformed list, or an image of the wrong kind or size; kDataLoss for truncated images.
Result<ImportSummary> ImportTum(const TumImportOptions& options);

namespace internal {
// A decimal timestamp in seconds ("1305031102.175304") as exact integer nanoseconds (parsed by
// hand: going through double would lose the last digits). false when it is not such a number.
bool ParseTimestampNs(std::string_view text, int64_t* ns);
// associate.py: indices (i into a, j into b) of the pairs with |a_i − b_j| < max_difference,
// closest first, each index used once; returned sorted by i. `a` and `b` sorted ascending.
std::vector<std::pair<size_t, size_t>> AssociateNearest(const std::vector<int64_t>& a, const std::vector<int64_t>& b,
                                                        int64_t max_difference_ns);
}  // namespace internal

}  // namespace holocap::capture
