// Writes a simulated take as a v1 sequence (docs/sequence-format.md): every frame set of a
// StudioSimulator through capture::SequenceWriter, plus groundtruth/mesh/NNNNNN.ply per frame.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>

#include "capture/simulator/studio_simulator.h"
#include "core/status.h"

namespace holocap::capture {

struct SimulateSequenceOptions {
  int64_t frames = 60;
  std::string name = "simulated";  // sequence.yaml name
  bool color_jpeg = false;
  bool overwrite = false;          // allow a non-empty output directory
  bool ground_truth = true;        // also write groundtruth/mesh/NNNNNN.ply
  // Called after each written frame with (frames done, total).
  std::function<void(int64_t, int64_t)> progress;
};

// kInvalidArgument for frames < 1 or a non-empty `out` without `overwrite`; errors of the writer
// (kDataLoss on a failed write) pass through with the file named.
Status SimulateSequence(StudioSimulator* simulator, const std::filesystem::path& out,
                        const SimulateSequenceOptions& options);

}  // namespace holocap::capture
