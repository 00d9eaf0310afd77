#include "tests/calib/charuco_board_subject.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <opencv2/aruco/charuco.hpp>

namespace holocap::testing {

Result<std::unique_ptr<CharucoBoardSubject>> CharucoBoardSubject::Create(const calib::BoardSpec& board,
                                                                         std::vector<Transform> world_T_board,
                                                                         double fps, int pixels_per_square) {
  HOLOCAP_RETURN_IF_ERROR(board.Validate());
  if (board.kind != calib::BoardSpec::Kind::kCharuco) return InvalidArgumentError("CharucoBoardSubject: not a ChArUco board");
  if (world_T_board.empty()) return InvalidArgumentError("CharucoBoardSubject: no poses");
  const std::vector<std::string>& names = calib::ArucoDictionaryNames();
  const int dict = static_cast<int>(std::find(names.begin(), names.end(), board.dictionary) - names.begin());
  const cv::Ptr<cv::aruco::CharucoBoard> charuco = cv::aruco::CharucoBoard::create(
      board.cols, board.rows, static_cast<float>(board.square_m), static_cast<float>(board.marker_m),
      cv::aruco::getPredefinedDictionary(dict));
  cv::Mat img;
  charuco->draw(cv::Size(board.cols * pixels_per_square, board.rows * pixels_per_square), img, 0, 1);

  auto s = std::unique_ptr<CharucoBoardSubject>(new CharucoBoardSubject());
  s->name_ = "charuco-board";
  s->fit_to_stage_ = false;
  s->poses_ = std::move(world_T_board);
  s->fps_ = fps;
  s->texture_ = ColorImage(img.cols, img.rows);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const uint8_t g = img.at<uint8_t>(y, x);
      s->texture_.at(x, y) = {g, g, g};
    }
  // The drawn image's top-left is the board frame's origin and its rows run along +y (checked by
  // the test that detects the board in this texture).
  const double w = board.cols * board.square_m, h = board.rows * board.square_m, d = 0.01;
  // 0-3 front face (textured), 4-7 the same corners for the sides, 8-11 the back face.
  const Eigen::Vector3d corners[4] = {{0, 0, 0}, {w, 0, 0}, {w, h, 0}, {0, h, 0}};
  const Eigen::Vector2f uvs[4] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  for (int k = 0; k < 4; ++k) s->local_.push_back(corners[k]);
  for (int k = 0; k < 4; ++k) s->local_.push_back(corners[k]);
  for (int k = 0; k < 4; ++k) s->local_.push_back(corners[k] + Eigen::Vector3d(0, 0, d));
  for (int k = 0; k < 12; ++k) s->uvs_.push_back(uvs[k % 4]);
  // Outward normals: front −z, back +z. (0,1,2) has normal +z by the right-hand rule, so the
  // front uses (0,2,1).
  s->triangles_ = {{0, 2, 1}, {0, 3, 2}, {8, 9, 10}, {8, 10, 11}};
  for (int k = 0; k < 4; ++k) {
    const int a = 4 + k, b = 4 + (k + 1) % 4, a2 = 8 + k, b2 = 8 + (k + 1) % 4;
    s->triangles_.push_back({a, b, b2});
    s->triangles_.push_back({a, b2, a2});
  }
  s->triangle_textured_.assign(s->triangles_.size(), 0);
  s->triangle_textured_[0] = s->triangle_textured_[1] = 1;
  s->vertex_colors_.assign(12, Rgb8{230, 230, 230});
  s->num_vertices_ = s->local_.size();
  HOLOCAP_RETURN_IF_ERROR(s->FinishLoading());
  return s;
}

void CharucoBoardSubject::RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const {
  const int n = static_cast<int>(poses_.size());
  const int i = std::clamp(static_cast<int>(std::floor(t_s * fps_ + 1e-6)), 0, n - 1);
  positions->resize(local_.size());
  for (size_t k = 0; k < local_.size(); ++k) (*positions)[k] = (poses_[i] * local_[k]).cast<float>();
}

}  // namespace holocap::testing
