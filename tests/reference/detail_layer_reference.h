// Plain C++/Eigen (double precision) twins of fusion/kernels/detail_layer.cl, per pixel rather than
// per pool slot, so they check the device's results independently of its ray layout.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <optional>
#include <vector>

#include "fusion/deformation_graph.h"
#include "fusion/detail_layer.h"
#include "fusion/warp_field.h"

namespace holocap::reference {

struct RefDetailCamera {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;
  Eigen::Isometry3d world_T_depth = Eigen::Isometry3d::Identity();
};

// One view's layer, per pixel: d̄ (0 = no ray) and S samples (tsdf, weight).
struct RefDetailLayer {
  std::vector<double> dbar;
  std::vector<Eigen::Vector2d> samples;  // #pixels × S
};

// The pixel skinning and the two warps (current and previous, in one graph) of detail_update.
struct RefDetailMotion {
  const fusion::DeformationGraph* graph = nullptr;
  const fusion::WarpField* current = nullptr;
  const fusion::WarpField* previous = nullptr;
  std::vector<std::array<int, 4>> pixel_nodes;      // #pixels
  std::vector<std::array<double, 4>> pixel_weights;  // #pixels
};

// detail_update: the new layer on `dbar` from the previous layer (null: none), the view's depth
// (metres, 0 invalid) and camera-frame normals (0 invalid), and the motion (null: no resampling,
// no skin requirement).
RefDetailLayer RefDetailUpdate(const RefDetailCamera& cam, const std::vector<double>& dbar,
                               const std::vector<float>& depth, const std::vector<Eigen::Vector3f>& normal,
                               const RefDetailLayer* previous, const RefDetailMotion* motion,
                               const fusion::DetailLayerOptions& o);

// detail_extract: the first +→− zero crossing per pixel (0: none).
std::vector<double> RefDetailExtract(const RefDetailLayer& layer, const fusion::DetailLayerOptions& o);

// detail_offsets over every view, then the weighted mean: per vertex the normal offset h, or
// nullopt when no view gives one. `coarse` is each view's d̄ image (0 = no hit).
struct RefDetailView {
  RefDetailCamera camera;
  std::vector<double> coarse;
  std::vector<double> detail;
};
std::vector<std::optional<double>> RefDetailOffsets(const std::vector<Eigen::Vector3d>& vertices,
                                                    const std::vector<Eigen::Vector3d>& normals,
                                                    const std::vector<RefDetailView>& views,
                                                    const fusion::DetailLayerOptions& o);

}  // namespace holocap::reference
