// Plain C++/Eigen reference for core/kernels/depth_to_vertex.cl, written independently of the
// kernel and of CameraModel: double precision, straight from the pinhole equations.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/image.h"

namespace holocap::reference {

struct PinholeK {
  double fx, fy, cx, cy;
};

// Row-major #height·#width points; `valid[i]` false where the depth is 0 or out of range.
void DepthToVertex(const DepthImage& depth, const PinholeK& k, double min_m, double max_m,
                   std::vector<Eigen::Vector3d>* points, std::vector<bool>* valid);

}  // namespace holocap::reference
