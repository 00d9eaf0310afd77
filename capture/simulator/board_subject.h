// A calibration board for the studio simulator (issue #10 §6): a rigid 1 cm thick plate whose
// front face (board z = 0, seen from the board's −z side, as OpenCV's board frame) carries the
// board drawn by calib::DrawBoard; it jumps to the next pose every 1/fps seconds, so frame f of a
// take shows poses[f] (no motion blur). CalibrationBoardPoses gives the poses of a calibration
// take through the stage: `holocap simulate --subject board:SPEC`.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(calib::BoardSpec board, calib::ParseBoardSpec("charuco:5x7:0.15:0.11:DICT_4X4_50"));
//   HOLOCAP_ASSIGN_OR_RETURN(auto subject,
//                            BoardSubject::Create(board, CalibrationBoardPoses(rig, board, 48), 30));
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "calib/board_spec.h"
#include "calib/rig.h"
#include "capture/simulator/subject.h"
#include "core/se3.h"

namespace holocap::capture {

class BoardSubject final : public Subject {
 public:
  // kInvalidArgument for a board that is not ChArUco, or no poses.
  static Result<std::unique_ptr<BoardSubject>> Create(const calib::BoardSpec& board, std::vector<Transform> world_T_board,
                                                      double fps, int pixels_per_square = 120);
  double duration_s() const override { return poses_.size() / fps_; }

 protected:
  void RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const override;

 private:
  std::vector<Eigen::Vector3d> local_;  // vertex positions in the board frame
  std::vector<Transform> poses_;
  double fps_ = 30;
};

// world_T_board of `frames` poses around the stage centre: centre within ±0.4 m in x and z and
// 1.2 ± 0.25 m high, frame f facing sensor f % N's colour camera, then turned ±30° about +Y,
// tilted ±20° and rolled ±20° (uniform, seeded): every bar sees it often, and its normals spread
// enough for the adjustment and the depth-to-colour fit.
std::vector<Transform> CalibrationBoardPoses(const calib::Rig& rig, const calib::BoardSpec& board, int frames,
                                             uint32_t seed = 5);

}  // namespace holocap::capture
