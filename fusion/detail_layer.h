// DetailLayer: the 2.5D detail layer (algorithm.md §13; Motion2Fusion Sec. 3.4, Fig. 9). One fine
// grid per depth view: each pixel that sees the coarse (5 mm) surface carries S samples along its
// viewing ray, `spacing_m` (2 mm) apart and centred on the coarse depth d̄ of that pixel (the
// coarse mesh rendered into the view). Each sample holds a TSDF value and a weight. Per frame
// (fusion/kernels/detail_layer.cl):
//   - detail_zbuffer    d̄: the coarse mesh's front-facing vertices z-buffered into the view with a
//                       (2·splat_px + 1)² footprint (32-bit atomic min on the depth's bits; a
//                       vertex splat rather than a raycast of the volume: 8 raycasts cost about
//                       0.8 s per frame on PoCL, and d̄ only centres the samples);
//   - detail_allocate   the rays of this frame: one pool slot per pixel with a coarse hit, from an
//                       atomic counter; the pool is bounded (max_rays per view) and rays that do not
//                       fit are counted and reported, never silently dropped;
//   - detail_update     resample the previous layer through the motion since the last frame: the
//                       samples of a ray share the pixel's skinning (WarpFusion::SkinPixels), so the
//                       map back to the previous frame, previous_warp ∘ current_warp⁻¹ with the
//                       node inverses blended (§2.4's local inverse), is one affine map per pixel;
//                       the previous layer is read bilinearly across pixels and linearly along its
//                       ray. Then the pixel's filtered depth is fused into the samples (truncated
//                       projective SDF, running weighted average, weight cap), only where the
//                       measurement lies on the coarse surface's layer (the same-surface test:
//                       |D − d̄| within the layer's half range) and faces the camera;
//   - detail_extract    the first +→− zero crossing along each ray with both samples observed
//                       at least min_weight: the detail depth map (0 where there is none); its
//                       4-neighbour pixel grid is the detail surface's connectivity;
//   - detail_offsets    per coarse mesh vertex and view, the signed offset along the vertex normal
//                       from the vertex to the detail surface on its viewing ray, weighted by the
//                       atlas' frontal weight (n·v)^normal_exponent; views where the vertex is
//                       occluded, seen obliquely (n·v < min_normal_dot), near a silhouette or an
//                       occlusion edge of the coarse depth, or where the offset exceeds
//                       max_offset_m, give nothing;
//   - detail_displace   x += h n with h the weighted mean over views.
// The caller recomputes the mesh normals (Apply does, on the host).
//
// Example usage (per frame, after the data volume is meshed):
//   HOLOCAP_ASSIGN_OR_RETURN(auto detail, fusion::DetailLayer::Create(registry, {}));
//   HOLOCAP_RETURN_IF_ERROR(detail.Update(views, mesh, motion, &report));
//   HOLOCAP_RETURN_IF_ERROR(detail.Apply(views, &mesh, &report));
#pragma once

#include <map>
#include <span>
#include <vector>

#include "core/cl/buffer.h"
#include "core/cl/depth_to_vertex.h"
#include "core/cl/program_registry.h"
#include "core/mesh.h"
#include "fusion/deformation_graph.h"
#include "fusion/device_views.h"
#include "fusion/warp_field.h"

namespace holocap::fusion {

struct DetailLayerOptions {
  int samples = 13;                // S samples per ray (§13: 11–15)
  float spacing_m = 0.002f;        // along the ray (§13: 2 mm)
  float truncation_m = 0.006f;     // μ of the detail TSDF (3 samples)
  float max_weight = 32.0f;        // weight cap (frames of memory)
  float min_weight = 2.0f;         // a zero crossing needs both samples observed this much
  float min_incidence = 0.3f;      // fuse only where the measured normal faces the camera this much
  int max_rays = 60000;            // pool per view; overflow counted in DetailReport
  int splat_px = 1;                // z-buffer footprint radius of a coarse vertex (3×3)
  // Superimposing (§13 proposal): frontal views only, bounded offsets, away from edges.
  float normal_exponent = 8.0f;    // the atlas' frontal weight (n·v)^k (§14)
  float min_normal_dot = 0.5f;     // views more oblique than 60° give nothing
  float visibility_m = 0.010f;     // |z_vertex − d̄| within this: the view sees the vertex
  float max_offset_m = 0.010f;     // |offset| above this: that view's detail is ignored
  int edge_radius_px = 2;          // a coarse depth step within this radius ...
  float edge_step_m = 0.02f;       // ... larger than this marks a silhouette / occlusion edge
  Status Validate() const;
};

// The motion of the tracked surface since the previous frame, for resampling the previous layer.
// `previous` is the previous frame's warp expressed in the current graph (the identity after a
// key frame or re-initialisation). Pixel skinning comes from WarpFusion::SkinPixels of this frame.
struct DetailMotion {
  const DeformationGraph* graph = nullptr;
  const WarpField* current = nullptr;
  const WarpField* previous = nullptr;
  std::vector<const cl::Buffer<cl_int4>*> pixel_nodes;       // per view of `views`, level 0
  std::vector<const cl::Buffer<cl::Float4>*> pixel_weights;  // per view of `views`, level 0
};

struct DetailReport {
  int rays = 0;              // rays in the layer this frame, all views
  int rays_dropped = 0;      // rays the full pools could not hold (max_rays per view)
  int resampled_rays = 0;    // rays that took data from the previous layer
  int moved_vertices = 0;    // coarse vertices with an applied offset
  double mean_offset_m = 0;  // mean |offset| over the moved vertices
  double max_offset_m = 0;
  double update_ms = 0, apply_ms = 0;  // wall times with a Finish each
};

class DetailLayer {
 public:
  // Errors: kInvalidArgument (options), kNotFound (kernels missing: the registry must hold
  // fusion::EmbeddedKernels()), kDeviceError.
  static Result<DetailLayer> Create(cl::ProgramRegistry& registry, const DetailLayerOptions& options);

  const DetailLayerOptions& options() const { return options_; }

  // Forget every view's layer (the next Update starts from the measurement alone).
  void Reset();

  // Renders `mesh` (this frame's coarse surface, world frame, with normals) into every view,
  // allocates the rays, resamples the previous layer of the same sensor through `motion` (none
  // when `motion` is null: after a reset, or on the frame that builds a key), and fuses the views'
  // depth. The mesh stays uploaded for Apply.
  Status Update(const DeviceViews& views, const TriangleMesh& mesh, const DetailMotion* motion, DetailReport* report);

  // Superimposes the detail of the last Update on `mesh`, the mesh that Update was given (same
  // vertices): moves vertices along their normals and recomputes area-weighted normals.
  Status Apply(const DeviceViews& views, TriangleMesh* mesh, DetailReport* report);

  // For tests: per view of the last Update, level-0 images (row-major).
  struct ViewImages {
    std::vector<float> reference_depth;  // d̄ (0: no coarse hit)
    std::vector<float> detail_depth;     // the zero crossing (0: none)
    std::vector<cl::Float4> samples;     // #pixels × S, (tsdf, weight, 0, 0); weight 0 where no ray
  };
  Result<ViewImages> Download(int sensor_index) const;

 private:
  struct ViewLayer {
    int width = 0, height = 0;
    cl::Buffer<cl_uint> zbuf;                             // d̄ as float bits; 0xFFFFFFFF: none
    cl::Buffer<cl_int> ray_of_pixel[2];                   // −1: no ray
    cl::Buffer<cl_float> ray_depth[2];                    // d̄ per ray
    cl::Buffer<cl_int> ray_pixel[2];                      // pixel per ray
    cl::Buffer<cl_float> samples[2];                      // 2 floats per sample (tsdf, weight)
    cl::Buffer<cl_float> detail_depth;
    int current = 0;                                      // which of the pairs is this frame's
    int previous_rays = -1;                               // rays in `current`; −1: no layer yet
    Transform world_T_depth = Transform::Identity();
  };

  cl::Context context_;
  DetailLayerOptions options_;
  ::cl::Kernel zbuffer_, allocate_, update_, extract_, offsets_;
  std::map<int, ViewLayer> layers_;  // by sensor index
  cl::Buffer<cl_int> counters_;  // rays allocated, per view of the last Update
  cl::Buffer<cl::Float4> nodes_current_, nodes_previous_;
  cl::Buffer<cl::Float4> vertices_, normals_;  // the mesh of the last Update
  size_t mesh_vertices_ = 0;
};

}  // namespace holocap::fusion
