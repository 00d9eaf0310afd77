#include "calib/board_detection.h"

#include <fmt/format.h>

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/aruco/charuco.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace holocap::calib {
namespace {

cv::Ptr<cv::aruco::Dictionary> Dictionary(const std::string& name) {
  const std::vector<std::string>& names = ArucoDictionaryNames();
  const int index = static_cast<int>(std::find(names.begin(), names.end(), name) - names.begin());
  return cv::aruco::getPredefinedDictionary(index);
}

// Smallest distance between neighbouring corners of a full chessboard detection.
double MinCornerSpacing(const std::vector<cv::Point2f>& corners, int cols, int rows) {
  double best = 1e30;
  for (int y = 0; y < rows; ++y)
    for (int x = 0; x < cols; ++x) {
      const cv::Point2f p = corners[y * cols + x];
      if (x + 1 < cols) best = std::min(best, static_cast<double>(cv::norm(p - corners[y * cols + x + 1])));
      if (y + 1 < rows) best = std::min(best, static_cast<double>(cv::norm(p - corners[(y + 1) * cols + x])));
    }
  return best;
}

// The detected ids' board coordinates must span an area, not a line (a line gives no homography).
bool SpansArea(const BoardSpec& board, const std::vector<int>& ids) {
  const std::vector<Eigen::Vector3d> object = board.ObjectPoints();
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (int id : ids) mean += object[id].head<2>();
  mean /= static_cast<double>(ids.size());
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
  for (int id : ids) {
    const Eigen::Vector2d d = object[id].head<2>() - mean;
    cov += d * d.transpose();
  }
  cov /= static_cast<double>(ids.size());
  const double min_eig = 0.5 * (cov.trace() - std::sqrt(std::max(0.0, cov.trace() * cov.trace() - 4 * cov.determinant())));
  return std::sqrt(std::max(0.0, min_eig)) > 0.25 * board.square_m;
}

void DetectChessboard(const BoardSpec& board, const cv::Mat& gray, const BoardDetectionOptions& options,
                      BoardDetection* out) {
  const cv::Size pattern(board.cols, board.rows);
  std::vector<cv::Point2f> corners;
  bool found = cv::findChessboardCorners(gray, pattern, corners,
                                         cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE);
  if (found) {
    const double spacing = MinCornerSpacing(corners, board.cols, board.rows);
    const int half = std::clamp(static_cast<int>(0.5 * spacing), 2, std::max(2, options.subpixel_half_window_px));
    cv::cornerSubPix(gray, corners, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 30, 1e-4));
  } else {
    // The sector-based detector copes with blur, low contrast and boards that touch the image edge;
    // its corners are already sub-pixel.
    corners.clear();
    found = cv::findChessboardCornersSB(gray, pattern, corners, cv::CALIB_CB_EXHAUSTIVE | cv::CALIB_CB_ACCURACY);
  }
  if (!found || static_cast<int>(corners.size()) != board.NumCorners()) {
    out->reason = fmt::format(
        "no {}x{} chessboard found (all {} inner corners must be visible; check that --board counts inner corners, not "
        "squares, and that the board is sharp and not cut off by the image edge)",
        board.cols, board.rows, board.NumCorners());
    return;
  }
  for (int i = 0; i < static_cast<int>(corners.size()); ++i) {
    out->ids.push_back(i);
    out->corners_px.emplace_back(corners[i].x, corners[i].y);
  }
  out->found = true;
}

void DetectCharuco(const BoardSpec& board, const cv::Mat& gray, const BoardDetectionOptions& options,
                   BoardDetection* out) {
  const cv::Ptr<cv::aruco::Dictionary> dictionary = Dictionary(board.dictionary);
  const cv::Ptr<cv::aruco::CharucoBoard> charuco =
      cv::aruco::CharucoBoard::create(board.cols, board.rows, static_cast<float>(board.square_m),
                                      static_cast<float>(board.marker_m), dictionary);
  std::vector<std::vector<cv::Point2f>> marker_corners, rejected;
  std::vector<int> marker_ids;
  const cv::Ptr<cv::aruco::DetectorParameters> params = cv::aruco::DetectorParameters::create();
  cv::aruco::detectMarkers(gray, dictionary, marker_corners, marker_ids, params, rejected);
  if (!marker_ids.empty()) {
    cv::aruco::refineDetectedMarkers(gray, charuco, marker_corners, marker_ids, rejected);
  }
  if (marker_ids.empty()) {
    out->reason = fmt::format(
        "no {} markers found (check the dictionary in --board, the lighting and the focus)", board.dictionary);
    return;
  }
  std::vector<cv::Point2f> corners;
  std::vector<int> ids;
  if (marker_ids.size() >= 2)
    cv::aruco::interpolateCornersCharuco(marker_corners, marker_ids, gray, charuco, corners, ids);
  if (static_cast<int>(ids.size()) < options.min_charuco_corners) {
    out->reason = fmt::format(
        "{} ArUco markers but only {} ChArUco corners found (needs at least {} of {}; check COLSxROWS in --board, it "
        "counts squares, and show more of the board)",
        marker_ids.size(), ids.size(), options.min_charuco_corners, board.NumCorners());
    return;
  }
  // interpolateCornersCharuco's own refinement stops half a pixel off on sharp (rendered)
  // edges; refine again, with a window that stays inside the white gap between a corner and the
  // nearest marker (the marker edges would pull the corner).
  double spacing = 1e30;
  const int nx = board.cols - 1;
  for (size_t i = 0; i < ids.size(); ++i)
    for (size_t j = i + 1; j < ids.size(); ++j) {
      const int dx = std::abs(ids[i] % nx - ids[j] % nx), dy = std::abs(ids[i] / nx - ids[j] / nx);
      if (dx + dy == 1) spacing = std::min(spacing, static_cast<double>(cv::norm(corners[i] - corners[j])));
    }
  if (spacing < 1e29) {
    const double gap_px = spacing * (board.square_m - board.marker_m) / (2 * board.square_m);
    const int half = std::clamp(static_cast<int>(0.8 * gap_px), 2, std::max(2, options.subpixel_half_window_px));
    cv::cornerSubPix(gray, corners, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-4));
  }
  for (int i = 0; i < static_cast<int>(ids.size()); ++i) {
    if (ids[i] < 0 || ids[i] >= board.NumCorners()) continue;
    out->ids.push_back(ids[i]);
    out->corners_px.emplace_back(corners[i].x, corners[i].y);
  }
  if (!SpansArea(board, out->ids)) {
    out->ids.clear();
    out->corners_px.clear();
    out->reason = fmt::format("the {} ChArUco corners found lie on one line; show more of the board", ids.size());
    return;
  }
  out->found = true;
}

Result<BoardDetection> Detect(const BoardSpec& board, const cv::Mat& gray, const BoardDetectionOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(board.Validate());
  if (gray.empty()) return InvalidArgumentError("DetectBoard: the image is empty");
  BoardDetection out;
  out.image_width = gray.cols;
  out.image_height = gray.rows;
  try {
    if (board.kind == BoardSpec::Kind::kChessboard) {
      DetectChessboard(board, gray, options, &out);
    } else {
      DetectCharuco(board, gray, options, &out);
    }
  } catch (const cv::Exception& e) {
    return InternalError(fmt::format("DetectBoard: OpenCV failed: {}", e.what()));
  }
  return out;
}

}  // namespace

Result<BoardDetection> DetectBoard(const BoardSpec& board, const Image<uint8_t>& gray,
                                   const BoardDetectionOptions& options) {
  const cv::Mat mat(gray.height(), gray.width(), CV_8UC1, const_cast<uint8_t*>(gray.data()));
  return Detect(board, mat, options);
}

Result<BoardDetection> DetectBoardInFile(const BoardSpec& board, const std::string& path,
                                         const BoardDetectionOptions& options) {
  if (!std::filesystem::is_regular_file(path)) return NotFoundError(fmt::format("{}: no such image file", path));
  cv::Mat gray;
  try {
    gray = cv::imread(path, cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception& e) {
    return NotFoundError(fmt::format("{}: cannot decode the image: {}", path, e.what()));
  }
  if (gray.empty())
    return NotFoundError(fmt::format("{}: cannot decode the image (PNG, JPEG, TIFF, BMP and PPM are read)", path));
  if (gray.depth() != CV_8U) gray.convertTo(gray, CV_8U);
  return Detect(board, gray, options);
}

Result<Image<uint8_t>> DrawBoard(const BoardSpec& board, int pixels_per_square) {
  HOLOCAP_RETURN_IF_ERROR(board.Validate());
  if (board.kind != BoardSpec::Kind::kCharuco)
    return InvalidArgumentError(fmt::format("DrawBoard: '{}' is not a ChArUco board (only ChArUco boards are drawn)",
                                            board.ToString()));
  if (pixels_per_square < 8)
    return InvalidArgumentError(fmt::format("DrawBoard: {} pixels per square, needs at least 8", pixels_per_square));
  const cv::Ptr<cv::aruco::CharucoBoard> charuco =
      cv::aruco::CharucoBoard::create(board.cols, board.rows, static_cast<float>(board.square_m),
                                      static_cast<float>(board.marker_m), Dictionary(board.dictionary));
  cv::Mat img;
  charuco->draw(cv::Size(board.cols * pixels_per_square, board.rows * pixels_per_square), img, 0, 1);
  Image<uint8_t> out(img.cols, img.rows);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) out.at(x, y) = img.at<uint8_t>(y, x);
  return out;
}

}  // namespace holocap::calib
