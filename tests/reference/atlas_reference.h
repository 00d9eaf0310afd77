// Plain C++/Eigen (double precision) reference of atlas/kernels/bake_atlas.cl: the same per-vertex
// view weights and per-texel blend, from host copies of the views.
#pragma once

#include <vector>

#include "atlas/atlas_baker.h"
#include "atlas/atlas_layout.h"
#include "atlas/photometric_refine.h"
#include "core/image.h"
#include "core/mesh.h"
#include "core/se3.h"

namespace holocap::reference {

struct RefPinhole {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;
};

struct RefAtlasView {
  Transform world_T_color = Transform::Identity();
  Transform world_T_depth = Transform::Identity();
  RefPinhole color, depth;
  std::vector<float> depth_m;    // depth.width × depth.height, 0 invalid
  std::vector<uint8_t> rgb;      // color.width × color.height × 3; empty = no colour
};

// Weights [vertex * #views + view], as vertex_view_weights.
std::vector<double> ReferenceVertexViewWeights(const TriangleMesh& mesh, const std::vector<RefAtlasView>& views,
                                               const atlas::AtlasOptions& options);

// Per-vertex colour by the same rule at the vertex itself (the weighted blend of the views that
// see it; the vertex's own colour where none does): the per-vertex baseline the atlas must beat.
std::vector<Rgb8> ReferenceVertexColors(const TriangleMesh& mesh, const std::vector<RefAtlasView>& views,
                                        const atlas::AtlasOptions& options);

// The atlas image, as bake_texels (texels outside the used squares black).
ColorImage ReferenceBakeAtlas(const TriangleMesh& mesh, const std::vector<RefAtlasView>& views,
                              const atlas::AtlasLayout& layout, const atlas::AtlasOptions& options);

// photometric_offsets of atlas/kernels/photometric_refine.cl: per vertex (target offset in metres,
// confidence), (0, 0) for none.
std::vector<Eigen::Vector2d> ReferencePhotometricTargets(const TriangleMesh& mesh, const std::vector<RefAtlasView>& views,
                                                         const atlas::RefineOptions& options);

// smooth_offsets × iterations from zero (the targets themselves for 0 iterations), then the
// apply_offsets clamp: the per-vertex offset each vertex moves by along its normal.
std::vector<double> ReferenceRefineOffsets(const TriangleMesh& mesh, const std::vector<Eigen::Vector2d>& targets,
                                           const atlas::RefineOptions& options);

}  // namespace holocap::reference
