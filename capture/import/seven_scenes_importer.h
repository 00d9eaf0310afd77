// Import of Microsoft 7-Scenes RGB-D sequences into the holocap sequence format v1.
//
// Input (one "seq-NN" folder, or a folder whose frames/ subfolder holds the frames):
//   frame-NNNNNN.depth.png  16-bit depth in millimetres; 0 = no data, 65535 = invalid (→ 0)
//   frame-NNNNNN.color.jpg  640x480 colour (copied byte for byte, not re-encoded)
//   frame-NNNNNN.pose.txt   4x4 row-major camera-to-world matrix, metres
//   camera-intrinsics.txt   optional 3x3 K; else the nominal fx = fy = 585, cx = 320, cy = 240
// Output: one sensor "kinect" (depth unit 0.001 m; colour uses the depth intrinsics and identity
// color_T_depth, since 7-Scenes colour is not registered to depth), frames at 30 fps
// (time_ns = round(frame * 1e9 / 30)), world_T_depth = the first pose (orthonormalised), and
// groundtruth/trajectory.txt with every pose as a TUM line stamped frame / 30 s.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(capture::ImportSummary s,
//       capture::ImportSevenScenes({.in_dir = "7scenes/redkitchen/seq-01", .out_dir = "takes/kitchen"}));
#pragma once

#include "capture/import/import_common.h"

namespace holocap::capture {

inline constexpr double kSevenScenesFps = 30.0;

// kNotFound naming the missing file (frame files must be numbered 0, 1, 2, ... without gaps, and
// each needs its depth, colour and pose files); kInvalidArgument naming the file for a bad pose
// (not 16 numbers, not rigid within 1e-2), a wrong image size or bit depth; kDataLoss for a
// truncated image or a failed write.
Result<ImportSummary> ImportSevenScenes(const ImportOptions& options);

}  // namespace holocap::capture
