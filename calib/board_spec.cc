#include "calib/board_spec.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <sstream>

namespace holocap::calib {
namespace {

std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> parts;
  std::string part;
  std::istringstream in(s);
  while (std::getline(in, part, sep)) parts.push_back(part);
  if (!s.empty() && s.back() == sep) parts.push_back("");
  return parts;
}

bool ParseInt(const std::string& s, int* out) {
  if (s.empty() || s.size() > 6) return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  *out = std::atoi(s.c_str());
  return true;
}

bool ParseMetres(const std::string& s, double* out) {
  if (s.empty()) return false;
  char* end = nullptr;
  *out = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && std::isfinite(*out);
}

constexpr const char* kUsage =
    "expected chessboard:COLSxROWS:SQUARE_M (inner corners, e.g. chessboard:9x6:0.025) or "
    "charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT (squares, e.g. charuco:5x7:0.04:0.02:DICT_6X6_250)";

}  // namespace

const std::vector<std::string>& ArucoDictionaryNames() {
  static const std::vector<std::string> names = {
      "DICT_4X4_50",   "DICT_4X4_100",  "DICT_4X4_250",  "DICT_4X4_1000", "DICT_5X5_50",
      "DICT_5X5_100",  "DICT_5X5_250",  "DICT_5X5_1000", "DICT_6X6_50",   "DICT_6X6_100",
      "DICT_6X6_250",  "DICT_6X6_1000", "DICT_7X7_50",   "DICT_7X7_100",  "DICT_7X7_250",
      "DICT_7X7_1000", "DICT_ARUCO_ORIGINAL"};
  return names;
}

int BoardSpec::NumCorners() const {
  return kind == Kind::kChessboard ? cols * rows : std::max(0, cols - 1) * std::max(0, rows - 1);
}

std::vector<Eigen::Vector3d> BoardSpec::ObjectPoints() const {
  std::vector<Eigen::Vector3d> points;
  const int nx = kind == Kind::kChessboard ? cols : cols - 1;
  const int ny = kind == Kind::kChessboard ? rows : rows - 1;
  const double origin = kind == Kind::kChessboard ? 0.0 : square_m;
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) points.emplace_back(origin + x * square_m, origin + y * square_m, 0.0);
  return points;
}

std::string BoardSpec::ToString() const {
  if (kind == Kind::kChessboard) return fmt::format("chessboard:{}x{}:{}", cols, rows, square_m);
  return fmt::format("charuco:{}x{}:{}:{}:{}", cols, rows, square_m, marker_m, dictionary);
}

Status BoardSpec::Validate() const {
  const std::string name = kind == Kind::kChessboard ? "chessboard" : "charuco";
  const int min_count = kind == Kind::kChessboard ? 2 : 3;
  if (cols < min_count || rows < min_count)
    return InvalidArgumentError(fmt::format(
        "board {}: {}x{} is too small; a {} needs at least {}x{} {}", ToString(), cols, rows, name, min_count,
        min_count, kind == Kind::kChessboard ? "inner corners" : "squares"));
  if (kind == Kind::kChessboard && cols == rows)
    return InvalidArgumentError(fmt::format(
        "board {}: a square chessboard ({}x{} inner corners) has no unique orientation; use one with an even and an odd "
        "count, e.g. 9x6",
        ToString(), cols, rows));
  if (!(square_m > 0) || square_m > 10)
    return InvalidArgumentError(fmt::format("board {}: square size {} m must be in (0, 10] metres (25 mm is 0.025)",
                                            ToString(), square_m));
  if (kind == Kind::kCharuco) {
    if (!(marker_m > 0) || marker_m >= square_m)
      return InvalidArgumentError(fmt::format("board {}: marker size {} m must be positive and smaller than the square "
                                              "size {} m",
                                              ToString(), marker_m, square_m));
    const std::vector<std::string>& names = ArucoDictionaryNames();
    if (std::find(names.begin(), names.end(), dictionary) == names.end())
      return InvalidArgumentError(fmt::format("board {}: unknown ArUco dictionary '{}' (e.g. DICT_4X4_50, DICT_5X5_100, "
                                              "DICT_6X6_250, DICT_7X7_1000, DICT_ARUCO_ORIGINAL)",
                                              ToString(), dictionary));
  }
  return OkStatus();
}

Result<BoardSpec> ParseBoardSpec(const std::string& text) {
  const std::vector<std::string> parts = Split(text, ':');
  BoardSpec b;
  if (parts.empty() || (parts[0] != "chessboard" && parts[0] != "charuco"))
    return InvalidArgumentError(fmt::format("board '{}': unknown kind '{}'; {}", text, parts.empty() ? "" : parts[0], kUsage));
  b.kind = parts[0] == "chessboard" ? BoardSpec::Kind::kChessboard : BoardSpec::Kind::kCharuco;
  const size_t expected = b.kind == BoardSpec::Kind::kChessboard ? 3 : 5;
  if (parts.size() != expected)
    return InvalidArgumentError(
        fmt::format("board '{}': {} ':'-separated parts, expected {}; {}", text, parts.size(), expected, kUsage));
  const size_t x = parts[1].find_first_of("xX");
  if (x == std::string::npos || !ParseInt(parts[1].substr(0, x), &b.cols) || !ParseInt(parts[1].substr(x + 1), &b.rows))
    return InvalidArgumentError(fmt::format("board '{}': size '{}' is not COLSxROWS (e.g. 9x6)", text, parts[1]));
  if (!ParseMetres(parts[2], &b.square_m))
    return InvalidArgumentError(fmt::format("board '{}': square size '{}' is not a number of metres", text, parts[2]));
  if (b.kind == BoardSpec::Kind::kCharuco) {
    if (!ParseMetres(parts[3], &b.marker_m))
      return InvalidArgumentError(fmt::format("board '{}': marker size '{}' is not a number of metres", text, parts[3]));
    b.dictionary = parts[4];
  }
  HOLOCAP_RETURN_IF_ERROR(b.Validate());
  return b;
}

}  // namespace holocap::calib
