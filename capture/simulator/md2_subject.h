// A vertex-animated Quake II MD2 model as a simulator subject.
//
// MD2 has no packaged reader in Debian 12 (assimp is not a dependency of holocap), so this is a
// small hand-written parser of the documented format (ident "IDP2", version 8), with every count
// and offset checked against the file size. Keyframes are played at 10 frames/s (the format's
// customary rate; the file stores no timing) with linear interpolation, looping over all frames.
// Vertices are the distinct (position, texture coordinate) corners, so seams are duplicated and
// the count and order are fixed. Quake's z-up axes map to y-up: (x, y, z) → (x, z, −y).
// The skin is the first skin path in the file or, failing that, <stem>.bmp/.png/.jpg/.pcx beside
// it; decoded with OpenCV. Without a readable skin the model is rendered grey, with a warning.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "capture/simulator/subject.h"
#include "core/status.h"

namespace holocap::capture {

class Md2Subject final : public Subject {
 public:
  static constexpr double kFramesPerSecond = 10.0;

  // kNotFound for a missing file; kDataLoss naming the file and the field for a truncated or
  // inconsistent file (a count or offset beyond its end, an index out of range).
  static Result<std::unique_ptr<Md2Subject>> Load(const std::filesystem::path& path);

  double duration_s() const override { return num_frames_ / kFramesPerSecond; }
  int num_keyframes() const { return num_frames_; }

 protected:
  void RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const override;

 private:
  int num_frames_ = 0;
  std::vector<Eigen::Vector3f> key_positions_;  // num_frames_ * #V, y-up
};

}  // namespace holocap::capture
