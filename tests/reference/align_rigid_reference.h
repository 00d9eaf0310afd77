// Plain Eigen (double) reference for the normal equations that solver/kernels/align_rigid.cl
// reduces on the device: the same residuals, gates and Jacobians, written from the formulas in
// solver/align_rigid.h, summed over host copies of the live and model maps.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/cl/camera_params.h"
#include "core/cl/depth_to_vertex.h"
#include "core/se3.h"

namespace holocap::reference {

struct RigidLiveMaps {  // one ViewLevel, downloaded
  cl::CameraParams camera{};
  std::vector<cl::Float4> vertex, normal;
  std::vector<float> depth_m, intensity, gradient;
};
struct RigidModelMaps {  // one RaycastMaps level, downloaded
  cl::CameraParams camera{};
  std::vector<cl::Float4> vertex, normal;
  std::vector<float> intensity;
};
struct RigidGates {
  double distance_gate_m, cos_angle_gate, photometric_weight, photometric_depth_gate_m, photometric_max_residual;
};
struct RigidSystem {
  Eigen::Matrix<double, 6, 6> jtj = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> jtr = Eigen::Matrix<double, 6, 1>::Zero();
  double icp_sq_sum = 0, photometric_sq_sum = 0;
  int icp_inliers = 0, photometric_samples = 0;
};

// ξ = (ω, υ), left increment of reference_T_live.
RigidSystem RigidNormalEquations(const RigidLiveMaps& live, const RigidModelMaps& model,
                                 const Transform& reference_T_live, const RigidGates& gates);

}  // namespace holocap::reference
