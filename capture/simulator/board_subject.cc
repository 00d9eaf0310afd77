#include "capture/simulator/board_subject.h"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>

#include "calib/board_detection.h"

namespace holocap::capture {
namespace {
constexpr double kPi = 3.14159265358979323846;
}  // namespace

Result<std::unique_ptr<BoardSubject>> BoardSubject::Create(const calib::BoardSpec& board,
                                                           std::vector<Transform> world_T_board, double fps,
                                                           int pixels_per_square) {
  if (world_T_board.empty()) return InvalidArgumentError("BoardSubject: no poses");
  HOLOCAP_ASSIGN_OR_RETURN(const Image<uint8_t> img, calib::DrawBoard(board, pixels_per_square));
  auto s = std::unique_ptr<BoardSubject>(new BoardSubject());
  s->name_ = "charuco-board";
  s->fit_to_stage_ = false;
  s->poses_ = std::move(world_T_board);
  s->fps_ = fps;
  s->texture_ = ColorImage(img.width(), img.height());
  for (int y = 0; y < img.height(); ++y)
    for (int x = 0; x < img.width(); ++x) {
      const uint8_t g = img.at(x, y);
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

void BoardSubject::RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const {
  const int n = static_cast<int>(poses_.size());
  const int i = std::clamp(static_cast<int>(std::floor(t_s * fps_ + 1e-6)), 0, n - 1);
  positions->resize(local_.size());
  for (size_t k = 0; k < local_.size(); ++k) (*positions)[k] = (poses_[i] * local_[k]).cast<float>();
}

std::vector<Transform> CalibrationBoardPoses(const calib::Rig& rig, const calib::BoardSpec& board, int frames,
                                             uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  const Eigen::Vector3d half(board.cols * board.square_m / 2, board.rows * board.square_m / 2, 0);
  std::vector<Transform> poses;
  for (int f = 0; f < frames; ++f) {
    const Eigen::Vector3d centre(0.4 * u(rng), 1.2 + 0.25 * u(rng), 0.4 * u(rng));
    const Eigen::Vector3d bar = rig.sensors[f % rig.sensors.size()].world_T_color().translation();
    Eigen::Vector3d to_bar = bar - centre;
    to_bar.y() = 0;
    const Eigen::Vector3d z = -to_bar.normalized();  // the board's +z points away from the bar
    const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitY()).normalized();
    Eigen::Matrix3d r;
    r << x, z.cross(x), z;
    r = Eigen::AngleAxisd(30 * kPi / 180 * u(rng), Eigen::Vector3d::UnitY()).toRotationMatrix() * r *
        Eigen::AngleAxisd(20 * kPi / 180 * u(rng), Eigen::Vector3d::UnitX()).toRotationMatrix() *
        Eigen::AngleAxisd(20 * kPi / 180 * u(rng), Eigen::Vector3d::UnitZ()).toRotationMatrix();
    Transform t = Transform::Identity();
    t.linear() = r;
    t.translation() = centre - r * half;
    poses.push_back(t);
  }
  return poses;
}

}  // namespace holocap::capture
