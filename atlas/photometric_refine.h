// PhotometricRefiner: moves each vertex of a frame's output mesh along its normal to where the
// colour cameras that see it agree best (multi-view photo-consistency, as in multi-view stereo
// mesh refinement), before the atlas is baked (atlas/kernels/photometric_refine.cl). The fused
// 5 mm surface misplaces texture edges by about a millimetre; a held-out camera then sees the
// atlas's edges displaced, and each rig view's texture lands at a slightly different place.
//
// Per vertex (`photometric_offsets`): the views with colour that see it (its depth pixel, nearest,
// within visibility_tolerance_m of its depth; n̂·v̂ ≥ min_normal_dot towards the colour camera,
// weight (n̂·v̂)²), at least min_views of them. For each of the 2·steps + 1 offsets t_k = k/steps ·
// range_m along n̂, a 5-point patch (the point and ±patch_m along two tangents) is projected into
// those views (bilinear RGB); the cost is the sum over the patch of the weighted variance of the
// views' colours. A vertex gets a target when its patch shows texture (the largest colour step
// from its centre to a patch point at t = 0 reaches min_contrast sRGB levels) and the cost minimum
// lies inside the range (not at ±range_m, beyond which the curve is unknown) and is distinct,
// d = (median − min) / median ≥ min_distinctness: target = the minimum's offset,
// refined by a parabola through its neighbours, with confidence d. Where the surface is uniform in
// colour the cost is flat and the vertex keeps its place.
// Then (`smooth_offsets`, smooth_iterations Jacobi sweeps on the device, no host round trip) the
// offsets o minimise Σ_v c_v (o_v − t_v)² + smooth_weight · Σ_edges (o_u − o_v)² over the mesh's
// edges, so vertices without a target follow their neighbours and single outliers are damped;
// (`apply_offsets`) each vertex moves by clamp(o_v, ±range_m) along its normal. Normals are kept.
//
// Measured on the full studio8 CesiumMan take (docs/benchmarks.md, "atlas"): it lowers the surface
// error against the ground truth and raises the held-out PSNR; the figures and the constants'
// sweep are there. Written by hand: no packaged library refines a mesh photometrically on OpenCL
// (OpenMVS's RefineMesh is a full MVS pipeline on the CPU, not packaged in Debian).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(atlas::PhotometricRefiner refiner, atlas::PhotometricRefiner::Create(registry, {}));
//   atlas::RefineReport report;
//   HOLOCAP_RETURN_IF_ERROR(refiner.Refine(views, rig, &mesh, &report));
#pragma once

#include "atlas/atlas_views.h"
#include "calib/rig.h"
#include "core/cl/buffer.h"
#include "core/cl/program_registry.h"
#include "core/mesh.h"
#include "core/status.h"
#include "fusion/device_views.h"

namespace holocap::atlas {

struct RefineOptions {
  bool enabled = true;
  float range_m = 0.006f;                 // search ±range along the normal; also the largest move
  int steps = 6;                          // offsets per side (13 in all, 1 mm apart)
  float patch_m = 0.002f;                 // the patch's tangent half-width
  float min_contrast = 5.0f;              // sRGB levels
  float min_distinctness = 0.2f;          // (median − min) / median of the cost curve
  float min_normal_dot = 0.3f;            // views more oblique than ~73° are not used
  float visibility_tolerance_m = 0.015f;  // |depth − z| within this: the view sees the vertex (as the atlas)
  int min_views = 2;
  float smooth_weight = 2.0f;             // per mesh edge, against confidence ∈ (0, 1] per target
  int smooth_iterations = 30;
  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct RefineReport {
  int vertices = 0;
  int targets = 0;            // vertices that found a distinct photo-consistent offset
  double mean_offset_m = 0;   // mean |applied offset| over all vertices
  double max_offset_m = 0;
  double ms = 0;              // upload, kernels and the read-back of the moved vertices
};

class PhotometricRefiner {
 public:
  PhotometricRefiner() = default;
  // kInvalidArgument (options), kNotFound (the registry lacks atlas::EmbeddedKernels()).
  static Result<PhotometricRefiner> Create(cl::ProgramRegistry& registry, const RefineOptions& options);

  // Moves mesh->vertices (world frame) in place; needs one unit normal per vertex. No views, or a
  // mesh without triangles, leaves it unchanged. kInvalidArgument (normals missing, an index out
  // of range, a view's sensor not in the rig, more than 32 views), kDeviceError.
  [[nodiscard]] Status Refine(const fusion::DeviceViews& views, const calib::Rig& rig, TriangleMesh* mesh,
                              RefineReport* report = nullptr);
  // The same from views the caller packed (once per frame for the refiner and the baker).
  [[nodiscard]] Status Refine(const PackedAtlasViews& views, TriangleMesh* mesh, RefineReport* report = nullptr);

  // The per-vertex (target offset, confidence) of the last Refine, for tests (confidence 0: none).
  Result<std::vector<cl_float2>> DownloadTargets() const;

  const RefineOptions& options() const { return options_; }

 private:
  cl::Context context_;
  RefineOptions options_;
  ::cl::Kernel offsets_, smooth_, apply_;
  cl::Buffer<cl_float4> vertices_, normals_;
  cl::Buffer<cl_float2> targets_;
  cl::Buffer<cl_float> offsets_a_, offsets_b_;
  cl::Buffer<cl_int> adjacency_start_, adjacency_;
  size_t num_vertices_ = 0;
  PackedAtlasViews packed_;
};

// The mesh's vertex adjacency (unique neighbours over the triangle edges, sorted) as CSR: start has
// #V + 1 entries. Shared with the reference.
void MeshAdjacency(const TriangleMesh& mesh, std::vector<int>* start, std::vector<int>* neighbours);

}  // namespace holocap::atlas
