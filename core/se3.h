// Rigid transforms and small rotation helpers on Eigen. Frames live in names: `world_T_depth`
// maps depth-camera points to world (Sophus's foo_T_bar), so `world_T_color = world_T_depth *
// depth_T_color`.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>

namespace holocap {

using Transform = Eigen::Isometry3d;  // a rigid transform, double precision

// exp: so(3) vector (axis * angle, radians) → rotation. Exact, stable near zero.
Eigen::Matrix3d So3Exp(const Eigen::Vector3d& omega);
// log: rotation → so(3) vector with angle in [0, π].
Eigen::Vector3d So3Log(const Eigen::Matrix3d& rotation);

// SE(3) as a 6-vector (ω, t) with the rotation part exponentiated and the translation taken as is
// (the "left so(3) increment plus translation" parameterisation of algorithm.md §4).
Transform MakeTransform(const Eigen::Vector3d& omega, const Eigen::Vector3d& translation);

// 16 numbers, row-major (rig.yaml's layout) ↔ Transform. FromRowMajor orthonormalises nothing;
// see IsRigid().
Transform TransformFromRowMajor(const std::array<double, 16>& m);
std::array<double, 16> TransformToRowMajor(const Transform& t);
// True when the rotation block is orthonormal with det +1 (within `tolerance`) and the last row is
// [0 0 0 1].
bool IsRigid(const Eigen::Matrix4d& m, double tolerance = 1e-6);
// The closest rotation (Frobenius norm, via SVD, det +1) to a nearly orthonormal matrix, e.g. a
// rotation read from a file with a few digits.
Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m);

// Rotation angle (radians) and translation distance between two transforms.
double RotationAngleBetween(const Transform& a, const Transform& b);
double TranslationDistance(const Transform& a, const Transform& b);

}  // namespace holocap
