// The holocap sequence format, version 1 (docs/sequence-format.md): reading with validation and
// writing. Every tool (simulator, importers, recorder, reconstruct, scan, eval) goes through here.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto reader, capture::SequenceReader::Open("takes/walk"));
//   for (int64_t f = 0; f < reader->info().frame_count; ++f) {
//     HOLOCAP_ASSIGN_OR_RETURN(capture::FrameSet set, reader->ReadFrameSet(f));
//   }
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "calib/rig.h"
#include "capture/frame.h"
#include "core/mesh.h"
#include "core/trajectory.h"
#include "core/status.h"

namespace holocap::capture {

struct SequenceInfo {
  std::string name;
  double fps = 30.0;
  int64_t frame_count = 0;
  std::string units = "m";   // world units; only "m" is accepted
  std::string up = "+y";     // world up axis; only "+y" is accepted
};

// One row of frames.csv.
struct FrameRow {
  int64_t frame = 0;
  int64_t time_ns = 0;
  std::vector<std::optional<int64_t>> sensor_stamp_ns;  // per rig sensor; nullopt = dropped
};

// A pose of groundtruth/trajectory.txt (TUM): world_T_depth of the moving sensor (core/trajectory.h).
using ::holocap::TimedPose;

// "000042": the six-digit file stem of frame `frame` (more digits past 999999).
std::string FrameStem(int64_t frame);


class SequenceReader {
 public:
  // Reads and validates sequence.yaml, rig.yaml and frames.csv. Errors name the file and the line
  // or key: kNotFound for a missing file or sensor folder, kInvalidArgument for malformed content.
  static Result<std::unique_ptr<SequenceReader>> Open(const std::filesystem::path& dir);

  const SequenceInfo& info() const { return info_; }
  const calib::Rig& rig() const { return rig_; }
  const std::vector<FrameRow>& rows() const { return rows_; }
  const std::filesystem::path& dir() const { return dir_; }

  // All present frames of one frame set, images decoded and checked (bit depth, channels, size
  // against rig.yaml). kDataLoss for a truncated or undecodable image, naming the file.
  Result<FrameSet> ReadFrameSet(int64_t frame) const;

  bool HasGroundTruthMeshes() const;
  Result<TriangleMesh> ReadGroundTruthMesh(int64_t frame) const;
  bool HasGroundTruthTrajectory() const;
  Result<std::vector<TimedPose>> ReadGroundTruthTrajectory() const;

  // Paths of one sensor's images for a frame (whether or not they exist).
  std::filesystem::path DepthPath(int sensor_index, int64_t frame) const;
  std::filesystem::path ColorPath(int sensor_index, int64_t frame) const;  // .png, else .jpg if present
  std::filesystem::path MaskPath(int sensor_index, int64_t frame) const;

  // Checks every frame's files against frames.csv (depth present for each present cell, no files
  // for a dropped cell), decodes the first frame set's images (every image with `deep`), and the
  // ground truth (trajectory line count; with `deep`, every mesh's vertex count). Problems are
  // collected, not returned one by one, so `holocap sequence check` can list them all.
  struct CheckOptions {
    bool deep = false;
    size_t max_problems = 50;  // stop collecting after this many (the counts stay exact)
  };
  struct CheckReport {
    int64_t cells = 0;            // frame rows × sensors
    int64_t dropped_cells = 0;    // empty cells in frames.csv
    int64_t depth_images = 0;     // present depth files
    int64_t color_images = 0;     // present colour files
    int64_t mask_images = 0;      // present mask files
    int64_t missing_images = 0;   // depth files missing for a present cell
    int64_t stray_images = 0;     // files present for a dropped cell
    int64_t decoded_images = 0;   // images decoded and checked
    int64_t gt_meshes = 0;        // groundtruth/mesh/NNNNNN.ply files for frames of the sequence
    bool gt_trajectory = false;
    std::vector<std::string> problems;  // each names the file
    bool ok() const { return problems.empty(); }
  };
  CheckReport Check(const CheckOptions& options) const;

 private:
  std::filesystem::path dir_;
  SequenceInfo info_;
  calib::Rig rig_;
  std::vector<FrameRow> rows_;
};

struct SequenceWriterOptions {
  bool color_jpeg = false;  // write colour as JPEG (quality 95) instead of PNG
  bool overwrite = false;   // allow writing into a non-empty directory
};

class SequenceWriter {
 public:
  // Creates the directory layout and writes rig.yaml. kInvalidArgument for an invalid rig or a
  // non-empty directory without `overwrite`.
  static Result<std::unique_ptr<SequenceWriter>> Create(const std::filesystem::path& dir,
                                                        const SequenceInfo& info, const calib::Rig& rig,
                                                        const SequenceWriterOptions& options = {});

  // Writes every frame of the set (frames absent from the set are recorded as dropped) and
  // appends its row. Frame numbers must be 0, 1, 2, ... in order. Depth (and colour, mask when not
  // empty) must have the rig's sizes and depth the rig's unit_m: kInvalidArgument otherwise.
  // kDataLoss on a failed write (disk full).
  Status WriteFrameSet(const FrameSet& set);
  // Copies an already encoded colour file (PNG or JPEG, extension kept) byte for byte as the
  // colour image of a frame already written, after checking that it decodes to the rig's colour
  // size with 3 channels (importers use it to avoid re-encoding). Errors as WriteFrameSet, and
  // kNotFound / kDataLoss for the source file.
  Status CopyColorFile(int sensor_index, int64_t frame, const std::filesystem::path& source);
  // groundtruth/mesh/NNNNNN.ply for frame `frame`.
  Status WriteGroundTruthMesh(int64_t frame, const TriangleMesh& mesh);
  // groundtruth/trajectory.txt, one TUM line per pose.
  Status WriteGroundTruthTrajectory(const std::vector<TimedPose>& poses);
  // Writes frames.csv and sequence.yaml (frame_count = rows written), each atomically. Call once.
  Status Finish();

 private:
  std::filesystem::path dir_;
  SequenceInfo info_;
  calib::Rig rig_;
  SequenceWriterOptions options_;
  std::vector<FrameRow> rows_;
  bool finished_ = false;
};

}  // namespace holocap::capture
