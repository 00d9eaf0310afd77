// Plain C++/Eigen references for fusion/kernels/build_views.cl, written from the equations in
// algorithm.md §2.1 and fusion/device_views.h, independently of the kernels and of the host code:
// double precision, one loop per pixel. Images are row-major #height by #width vectors; depth in
// metres with 0 = invalid. Each function takes its stage's input explicitly, so a test can feed it
// the device's output of the previous stage and compare one kernel at a time.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "core/image.h"
#include "reference/depth_to_vertex.h"

namespace holocap::reference {

// Bilateral filter of raw depth counts. A pixel is valid when its count is non-zero and
// min_m ≤ count·unit ≤ max_m. For a valid centre p, valid neighbours q in the (2·radius+1)² window
// with |d_q − d_p| ≤ max_delta_m get weight exp(−(d_q − d_p)²/σ_r² − |q − p|²/σ_s²); the result is
// the weighted mean. Invalid pixels give 0.
std::vector<double> BilateralFilter(const DepthImage& depth, double min_m, double max_m, int radius,
                                    double sigma_range_m, double sigma_space_px, double max_delta_m);

struct Maps {
  std::vector<Eigen::Vector3d> vertex;  // depth-camera frame, metres
  std::vector<Eigen::Vector3d> normal;  // unit, n·p < 0
  std::vector<bool> vertex_valid;
  std::vector<bool> normal_valid;
};

// Vertex map by back-projection and normal map by the cross product of the x and y tangents.
// Per axis: central difference p(+1) − p(−1) when both neighbours are valid and
// |d(−1) − d(+1)| < central_max_m; else the one-sided difference towards the valid neighbour with
// the smaller |Δd| (the + side on a tie) when that |Δd| < one_sided_max_m; else no normal.
Maps DepthToMaps(const std::vector<double>& depth_m, int width, int height, const PinholeK& k,
                 double central_max_m, double one_sided_max_m);

// Intrinsics of the next pyramid level: f/2 and c' = (c + 0.5)/2 − 0.5 (the coarse pixel centre is
// the centre of its 2×2 block).
PinholeK HalveIntrinsics(const PinholeK& k);

// (width/2)·(height/2) coarse depth: for each 2×2 block, the mean of the valid depths within
// max_delta_m of the block's smallest valid depth; 0 when the block has none.
std::vector<double> PyramidDown(const std::vector<double>& fine_m, int width, int height, double max_delta_m);

// Colour of each valid depth pixel: q = color_T_depth · unproject(u, v, d) and the colour pixel
// nearest to the pinhole projection of q (round half up), packed 0xFFBBGGRR; 0 where the depth is
// invalid, q_z ≤ 0 or the pixel falls outside `rgb`.
std::vector<uint32_t> RegisterColor(const std::vector<double>& depth_m, int width, int height, const PinholeK& k,
                                    const ColorImage& rgb, const PinholeK& color_k,
                                    const Eigen::Isometry3d& color_T_depth);

// Luminance (0.299 R + 0.587 G + 0.114 B)/255 of each pixel with alpha set; 0 elsewhere.
std::vector<double> ColorToIntensity(const std::vector<uint32_t>& color);

// Coarse intensity: the mean of the block's intensities that are > 0, where the coarse depth is
// valid; 0 elsewhere.
std::vector<double> PyramidDownIntensity(const std::vector<double>& fine, int width, int height,
                                         const std::vector<double>& coarse_depth_m);

// (dI/du, dI/dv) by central differences, each 0 unless the pixel and both of its neighbours along
// that axis have intensity > 0.
std::vector<Eigen::Vector2d> IntensityGradient(const std::vector<double>& intensity, int width, int height);

}  // namespace holocap::reference
