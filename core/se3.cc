#include "core/se3.h"

#include <Eigen/SVD>
#include <cmath>

namespace holocap {

namespace {
Eigen::Matrix3d Hat(const Eigen::Vector3d& w) {
  Eigen::Matrix3d m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}
}  // namespace

Eigen::Matrix3d So3Exp(const Eigen::Vector3d& omega) {
  const double theta2 = omega.squaredNorm();
  const Eigen::Matrix3d w = Hat(omega);
  double a, b;
  if (theta2 < 1e-12) {
    a = 1.0 - theta2 / 6.0;
    b = 0.5 - theta2 / 24.0;
  } else {
    const double theta = std::sqrt(theta2);
    a = std::sin(theta) / theta;
    b = (1.0 - std::cos(theta)) / theta2;
  }
  return Eigen::Matrix3d::Identity() + a * w + b * w * w;
}

Eigen::Vector3d So3Log(const Eigen::Matrix3d& rotation) {
  // Eigen's AngleAxis handles the θ≈π case through the quaternion.
  const Eigen::AngleAxisd aa(Eigen::Quaterniond(rotation).normalized());
  double angle = aa.angle();
  Eigen::Vector3d axis = aa.axis();
  if (angle > M_PI) {
    angle = 2.0 * M_PI - angle;
    axis = -axis;
  }
  return axis * angle;
}

Transform MakeTransform(const Eigen::Vector3d& omega, const Eigen::Vector3d& translation) {
  Transform t = Transform::Identity();
  t.linear() = So3Exp(omega);
  t.translation() = translation;
  return t;
}

Transform TransformFromRowMajor(const std::array<double, 16>& m) {
  Eigen::Matrix4d mat;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) mat(r, c) = m[r * 4 + c];
  Transform t;
  t.matrix() = mat;
  return t;
}

std::array<double, 16> TransformToRowMajor(const Transform& t) {
  std::array<double, 16> out{};
  const Eigen::Matrix4d& mat = t.matrix();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out[r * 4 + c] = mat(r, c);
  return out;
}

bool IsRigid(const Eigen::Matrix4d& m, double tolerance) {
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
  if (!m.allFinite()) return false;
  if ((r * r.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > tolerance) return false;
  if (std::abs(r.determinant() - 1.0) > tolerance) return false;
  return std::abs(m(3, 0)) <= tolerance && std::abs(m(3, 1)) <= tolerance &&
         std::abs(m(3, 2)) <= tolerance && std::abs(m(3, 3) - 1.0) <= tolerance;
}

double RotationAngleBetween(const Transform& a, const Transform& b) {
  return So3Log(a.linear().transpose() * b.linear()).norm();
}

Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

double TranslationDistance(const Transform& a, const Transform& b) {
  return (a.translation() - b.translation()).norm();
}

}  // namespace holocap
