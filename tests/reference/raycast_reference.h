// Plain C++ reference for fusion/kernels/raycast.cl over host bricks (TsdfVolume::Download or the
// bricks handed to Upload): a std::unordered_map brick lookup instead of the device hash table,
// Eigen float vectors, the same marching rule (skip unallocated bricks to their far face, steps of
// 0.8·tsdf·μ clamped to [voxel, max_step], trilinear samples over weight > 0 voxels, +→− crossing
// by linear interpolation plus one regula-falsi step, normals from central differences).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <unordered_map>
#include <vector>

#include "core/se3.h"
#include "fusion/tsdf_volume.h"

namespace holocap::reference {

struct RaycastCamera {
  float fx, fy, cx, cy;
  int width, height;
};

struct RaycastPixel {
  bool hit = false;
  Eigen::Vector3f vertex = Eigen::Vector3f::Zero();  // camera frame, metres
  Eigen::Vector3f normal = Eigen::Vector3f::Zero();  // camera frame, unit
  Eigen::Vector3f rgb = Eigen::Vector3f::Zero();     // trilinear colour 0..255
  float intensity = 0.0f;                            // 0 without colour
};

class HostTsdf {
 public:
  HostTsdf(const fusion::HostBricks& bricks, float voxel_m, float truncation_m);
  bool Allocated(const Eigen::Vector3i& brick) const;
  // Trilinear sample at world point p; false when a corner is unallocated or has weight 0.
  bool Sample(const Eigen::Vector3f& p, float* tsdf, Eigen::Vector3f* rgb = nullptr, bool* has_color = nullptr) const;
  float voxel_m() const { return voxel_m_; }
  float truncation_m() const { return truncation_m_; }

 private:
  const fusion::HostBricks& bricks_;
  float voxel_m_, truncation_m_;
  std::unordered_map<int64_t, int> index_;
};

// Row-major #height·#width pixels.
std::vector<RaycastPixel> Raycast(const HostTsdf& tsdf, const RaycastCamera& camera, const Transform& world_T_camera,
                                  float min_depth_m, float max_depth_m, float max_step_m);

}  // namespace holocap::reference
