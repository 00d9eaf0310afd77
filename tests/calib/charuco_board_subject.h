// A ChArUco calibration board for the studio simulator (tests only): a rigid 1 cm thick plate
// whose front face (board z = 0, seen from the board's −z side, as OpenCV's board frame) carries
// the board texture drawn by cv::aruco::CharucoBoard::draw; it jumps to the next pose in `poses`
// every 1/fps seconds, so frame f of a take shows poses[f] (no motion blur).
#pragma once

#include <memory>
#include <vector>

#include "calib/board_spec.h"
#include "capture/simulator/subject.h"
#include "core/se3.h"

namespace holocap::testing {

class CharucoBoardSubject final : public capture::Subject {
 public:
  // kInvalidArgument for a board that is not ChArUco or no poses.
  static Result<std::unique_ptr<CharucoBoardSubject>> Create(const calib::BoardSpec& board,
                                                             std::vector<Transform> world_T_board, double fps,
                                                             int pixels_per_square = 120);
  double duration_s() const override { return poses_.size() / fps_; }

 protected:
  void RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const override;

 private:
  std::vector<Eigen::Vector3d> local_;  // vertex positions in the board frame
  std::vector<Transform> poses_;
  double fps_ = 30;
};

}  // namespace holocap::testing
