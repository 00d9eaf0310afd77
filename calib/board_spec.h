// A calibration target: a chessboard (counted in inner corners) or a ChArUco board (counted in
// squares), its square size in metres and, for ChArUco, the marker size and ArUco dictionary.
// Parsed from the CLI's --board text.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(calib::BoardSpec board, calib::ParseBoardSpec("chessboard:9x6:0.025"));
//   std::vector<Eigen::Vector3d> p = board.ObjectPoints();  // 54 corners, board frame, metres
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/status.h"

namespace holocap::calib {

struct BoardSpec {
  enum class Kind { kChessboard, kCharuco };
  Kind kind = Kind::kChessboard;
  // Chessboard: inner corners per row (cols) and per column (rows), as cv::findChessboardCorners'
  // patternSize. ChArUco: squares along x (cols) and y (rows), as cv::aruco::CharucoBoard.
  int cols = 0;
  int rows = 0;
  double square_m = 0;  // side of one square
  double marker_m = 0;  // ChArUco only: side of one marker (< square_m)
  std::string dictionary;  // ChArUco only: an OpenCV predefined name, e.g. "DICT_6X6_250"

  // Corners the detector can return: cols·rows (chessboard) or (cols−1)·(rows−1) (ChArUco).
  int NumCorners() const;
  // Corner i in the board frame (metres, z = 0), in detector id order: row-major over the inner
  // corners, first corner at (0, 0) for a chessboard and at (square, square) for ChArUco (OpenCV's
  // CharucoBoard::chessboardCorners).
  std::vector<Eigen::Vector3d> ObjectPoints() const;
  // "chessboard:9x6:0.025" or "charuco:5x7:0.04:0.02:DICT_6X6_250" (ParseBoardSpec's input).
  std::string ToString() const;
  Status Validate() const;
};

// Parses "chessboard:COLSxROWS:SQUARE_M" (inner corners) or
// "charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT" (squares; DICT one of OpenCV's DICT_4X4_50 …
// DICT_7X7_1000, DICT_ARUCO_ORIGINAL). kInvalidArgument naming the part that is wrong.
Result<BoardSpec> ParseBoardSpec(const std::string& text);

// OpenCV's predefined ArUco dictionary names, in cv::aruco::PREDEFINED_DICTIONARY_NAME order.
const std::vector<std::string>& ArucoDictionaryNames();

}  // namespace holocap::calib
