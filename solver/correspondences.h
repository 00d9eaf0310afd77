// Correspondences: the 3D point pairs the non-rigid solve consumes as point-to-point residuals
// (algorithm.md §5.1 "M2F adds dense point-to-point pairs", §5.3 E_corr, §7 forward/backward
// matching). Any source fits (previous-frame prediction, descriptor nearest neighbours, the learned
// spectral embedding of §2.5): it names a key-mesh vertex, the data-frame point that vertex should
// warp to, and a confidence. Outliers are expected; the solver applies the robust φ of §5.9.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace holocap::solver {

struct Correspondence {
  int32_t vertex = -1;                            // key-mesh vertex index, in [0, #V)
  Eigen::Vector3f target = Eigen::Vector3f::Zero();  // where it should land: world (data) frame, metres
  float confidence = 1.0f;                        // ≥ 0, multiplies the term weight; 0 ignores the pair
};

using Correspondences = std::vector<Correspondence>;

}  // namespace holocap::solver
