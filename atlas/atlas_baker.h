// AtlasBaker: textures a frame's output mesh with the per-triangle atlas of algorithm.md §14,
// blended from every colour camera of the frame (atlas/kernels/bake_atlas.cl).
//
// Per frame: the mesh (world frame, unit per-vertex normals, fused vertex colours) is uploaded;
// `vertex_view_weights` gives each vertex a weight per view, disc · max(0, n̂·v̂)^(2k) (frontal views
// win; occluding depth edges within a few pixels lower it); `bake_squares` then colours every texel
// of the layout (atlas_layout.h) from the views that see its surface point: visible in that view's
// depth (within vis_tol_m, so occluded and unobserved points are skipped), projected into the
// undistorted colour image through the depth→colour extrinsic (world_T_color = world_T_depth ·
// color_T_depth⁻¹), bilinear. Texels no camera sees take the fused vertex colour. Colour is
// blended in sRGB, as stored (docs/formats.md). Both kernels run back to back without a host wait;
// the atlas is read back once.
//
// The views are BuildViews' device images of the same frame set (fusion/device_views.h): the
// filtered depth in metres and the undistorted colour at its full resolution.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(atlas::AtlasBaker baker, atlas::AtlasBaker::Create(registry, {}));
//   HOLOCAP_RETURN_IF_ERROR(baker.Bake(views, rig, &mesh));   // sets mesh.corner_uvs, mesh.texture
#pragma once

#include "atlas/atlas_layout.h"
#include "atlas/atlas_views.h"
#include "calib/rig.h"
#include "core/cl/buffer.h"
#include "core/cl/program_registry.h"
#include "core/mesh.h"
#include "core/status.h"
#include "fusion/device_views.h"

namespace holocap::atlas {

struct AtlasOptions {
  AtlasLayoutOptions layout;
  float normal_exponent = 4.0f;          // k of w_n = max(0, n̂·v̂)^k (3DT-R RenderColor.cginc)
  float min_normal_dot = 0.1f;           // w_n = 0 below (DotProductNormalWeightThreshold) [guess]
  float visibility_tolerance_m = 0.015f; // |depth − z| within this = visible [guess; F4D's 0.5 cm
                                         // is for nearest-point gating, our mesh is 5 mm voxels]
  // Depth samples within this many pixels, every step: 3DT-R samples 6 px at step 2 at ~1k depth
  // resolution; at 320×288 that reaches 4 cm and cost 2.6 dB on the held-out test (27.4 dB vs
  // 30.0 at 2 px, atlas_test HeldOutViewMatchesTheGroundTruthTexture) [measured].
  int discontinuity_radius_px = 2;
  int discontinuity_step_px = 2;
  float discontinuity_tolerance_m = 0.02f;  // a sample nearer than the vertex by more occludes
  float min_weight = 1e-6f;              // Σw at or below: the fused vertex colour
  // A triangle blends only the views whose largest corner weight reaches this fraction of its best
  // view's (w ∝ (n̂·v̂)^8: a view 45° more oblique than a frontal one weighs 6 %). On reconstructed
  // 5 mm meshes 0.05 changes the held-out PSNR by −0.01 dB (27.38 vs 27.39) and cuts the 50k bake
  // from 80 to 54 ms; on CesiumMan's own 4680-triangle mesh, whose triangles span centimetres,
  // it costs 1.8 dB (28.3 vs 30.0), so use 0 for coarse meshes [measured, docs/benchmarks.md].
  float min_relative_weight = 0.05f;
  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct AtlasTimings {
  double upload_ms = 0;  // mesh and view packing
  double bake_ms = 0;    // both kernels and the atlas read-back
};

class AtlasBaker {
 public:
  AtlasBaker() = default;
  // kInvalidArgument (options), kNotFound (the registry lacks atlas::EmbeddedKernels()).
  static Result<AtlasBaker> Create(cl::ProgramRegistry& registry, const AtlasOptions& options);

  // Sets mesh->corner_uvs (3 per triangle) and mesh->texture from `views` (at most 32). The mesh
  // needs one unit normal per vertex; vertex colours are optional (fallback grey).
  // kInvalidArgument (no triangles, normals missing, an index out of range, a view's sensor not in
  // the rig), kResourceExhausted (the mesh does not fit the atlas: see AtlasLayout::For),
  // kDeviceError.
  [[nodiscard]] Status Bake(const fusion::DeviceViews& views, const calib::Rig& rig, TriangleMesh* mesh,
                            AtlasTimings* timings = nullptr);
  // The same from views the caller packed (once per frame for the refiner and the baker).
  [[nodiscard]] Status Bake(const PackedAtlasViews& views, TriangleMesh* mesh, AtlasTimings* timings = nullptr);

  const AtlasOptions& options() const { return options_; }

 private:
  cl::Context context_;
  AtlasOptions options_;
  ::cl::Kernel weights_, texels_;
  cl::Buffer<cl_float4> vertices_, normals_;
  cl::Buffer<cl_int> triangles_;
  cl::Buffer<cl_uint> colors_;
  cl::Buffer<cl_float> weights_buffer_;
  cl::Buffer<cl_uchar> atlas_;
  PackedAtlasViews packed_;
};

}  // namespace holocap::atlas
