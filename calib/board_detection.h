// Finds a calibration target in one image: chessboard corners (cv::findChessboardCorners, then
// cv::cornerSubPix; cv::findChessboardCornersSB as a fallback) or ChArUco corners (ArUco markers,
// then cv::aruco::interpolateCornersCharuco, which refines them to sub-pixel). A view without a
// usable target is not an error: it comes back with found = false and the reason, so a calibration
// can report every rejected view.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(calib::BoardDetection d, calib::DetectBoardInFile(board, "left01.jpg"));
//   if (!d.found) spdlog::warn("left01.jpg: {}", d.reason);  // "no 9x6 chessboard found: ..."
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "calib/board_spec.h"
#include "core/image.h"
#include "core/status.h"

namespace holocap::calib {

struct BoardDetectionOptions {
  // cornerSubPix half window for chessboard corners (OpenCV's calibration sample uses 11); shrunk
  // to half the corner spacing on small boards so the window never spans two corners.
  int subpixel_half_window_px = 11;
  // ChArUco: fewest interpolated corners for a usable view (a homography needs 4; more keep the
  // view from being nearly degenerate).
  int min_charuco_corners = 6;
};

struct BoardDetection {
  bool found = false;
  std::string reason;  // why not found (empty when found)
  int image_width = 0;
  int image_height = 0;
  std::vector<int> ids;                   // indices into BoardSpec::ObjectPoints()
  std::vector<Eigen::Vector2d> corners_px;  // same order as ids, OpenCV pixel convention
};

// `gray` is 8-bit grey. Returns an error only for an empty image or an invalid board.
Result<BoardDetection> DetectBoard(const BoardSpec& board, const Image<uint8_t>& gray,
                                   const BoardDetectionOptions& options = {});

// Reads `path` (any format cv::imread knows; colour is converted to grey) and detects. kNotFound
// when the file cannot be read or decoded.
Result<BoardDetection> DetectBoardInFile(const BoardSpec& board, const std::string& path,
                                         const BoardDetectionOptions& options = {});

// The printable image of a ChArUco board (cv::aruco::CharucoBoard::draw, no margin, one bit per
// module): `pixels_per_square` per square; the image's top-left is the board frame's origin and
// its rows run along board +y. kInvalidArgument for a chessboard spec or a size under 8 px.
Result<Image<uint8_t>> DrawBoard(const BoardSpec& board, int pixels_per_square);

}  // namespace holocap::calib
