// WarpFusion: non-rigid fusion through the embedded-deformation warp, on the device
// (fusion/kernels/warp_volume.cl; algorithm.md §8, §10.2–§10.4, §11):
//   - the §8 alignment residual of each warped key vertex against the views (projective form);
//   - §10.3 pixel skinning: the warped key mesh z-buffered per view; a depth pixel within
//     association_m of its z-buffer vertex copies that vertex's node ids and (heat) weights, any
//     other pixel is skinned by Euclidean distance to the warped nodes;
//   - §10.2 fusion of the views into the key volume: every key voxel is skinned (Euclidean, key
//     space, SkinPoints' rule with the radius enlarged by μ), warped, projected, and fused under the
//     same-surface test (eq. 10, C = 0.8), weighted (ñ·n_d + 0.5)/1.5 · (1.2 m/d)²; voxels whose nodes reach the
//     replace residual (0.7) are reset first, so new data replaces them;
//   - §11 the volume warp: each key cube (8 observed, warped corners, one in the band) is dropped
//     when distorted (edge outside [0.5, 2] voxels, a flipped tetrahedron), else rasterised into the
//     data lattice through its 6-tetrahedron split; collisions keep the smaller |d| by a 64-bit
//     atomic min on (|d| bits, cube id), the id packed from the cube's key voxel coordinate, so the
//     result depends neither on work-item order nor on the pool slots the key bricks occupy.
// The caller then blends the current depth into the data volume (VolumeIntegrator) and meshes it.
//
// Key-volume bricks do not grow while a key is in use: new surface enters through the data
// volume and becomes key content at the next key frame (the caller's policy, server/pipeline.h).
//
// Example usage (per key, then per frame):
//   HOLOCAP_ASSIGN_OR_RETURN(auto wf, fusion::WarpFusion::Create(registry, key, data, {}));
//   HOLOCAP_RETURN_IF_ERROR(wf.SetKey(graph, key));
//   HOLOCAP_RETURN_IF_ERROR(wf.SetWarp(graph, warp, node_residuals));
//   HOLOCAP_RETURN_IF_ERROR(wf.SkinPixels(views, warped_vertices, warped_normals, n, vertex_nodes, vertex_weights));
//   HOLOCAP_RETURN_IF_ERROR(wf.FuseKey(views, &key, &report));
//   HOLOCAP_RETURN_IF_ERROR(wf.WarpToData(key, &data, &report));
//
// Device requirements: cl_khr_int64_base_atomics (the hash) and cl_khr_int64_extended_atomics
// (the collision vote); Create fails with kUnavailable naming the missing extension.
#pragma once

#include <span>
#include <vector>

#include "core/cl/buffer.h"
#include "core/cl/depth_to_vertex.h"
#include "core/cl/program_registry.h"
#include "fusion/deformation_graph.h"
#include "fusion/device_views.h"
#include "fusion/tsdf_volume.h"
#include "fusion/warp_field.h"

namespace holocap::fusion {

struct WarpFusionOptions {
  float same_surface_min = 0.8f;      // C of eq. 10
  float association_m = 0.010f;       // pixel ↔ z-buffered warped key vertex, §10.3 (10 mm)
  int splat_px = 1;                   // z-buffer footprint radius in pixels (3×3)
  float free_space_weight = 0.5f;     // weight of a free-space observation in key fusion
  float distance_ref_m = 1.2f;        // key-fusion weight × (distance_ref_m / d)² (§10.4's factor)
  float replace_residual = 0.7f;      // §8: voxels with a node residual ≥ this are reset / not warped
  float residual_normal_min = 0.75f;  // §8: residual 1 when n_d·ñ is not above this
  float residual_mu_m = 0.025f;       // μ of the §8 residual (the volume's truncation)
  float skin_extra_radius_m = 0.025f; // voxel and pixel skinning radius = 3σ + this (F4D: + μ)
  float edge_min = 0.5f;              // §11 distortion test, in voxel sizes
  float edge_max = 2.0f;
  float warped_weight_scale = 1.0f;   // weight of warped key content in the data volume
  Status Validate() const;
};

// The node rows of the kernels: 4 float4 per node, (R row 0 | g.x), (R row 1 | g.y),
// (R row 2 | g.z), (t | 0).
std::vector<cl::Float4> WarpNodeRows(const DeformationGraph& graph, const WarpField& warp);

// Per key pool slot, the nodes that can skin some voxel of the brick: within
// (3σ + extra_radius_m) + the brick's half diagonal of its centre. CSR over `coords`' order.
struct BrickCandidates {
  std::vector<int32_t> offsets;  // #bricks + 1
  std::vector<int32_t> nodes;
};
BrickCandidates ComputeBrickCandidates(const DeformationGraph& graph, std::span<const Eigen::Vector3i> coords,
                                       float voxel_m, float extra_radius_m);

struct WarpFusionReport {
  int key_bricks = 0;        // key pool bricks processed
  int data_bricks = 0;       // data bricks after the warp (before blending)
  int data_dropped = 0;      // data bricks the full pool could not hold (TsdfVolume's policy)
  int warped_cubes = 0;      // key cubes rasterised into the data volume
  double residual_ms = 0, skin_ms = 0, fuse_ms = 0, warp_ms = 0;  // wall times (with a Finish each)
};

class WarpFusion {
 public:
  // Errors: kInvalidArgument (options, volumes of different voxel sizes), kUnavailable (device
  // extensions), kNotFound (kernels missing: the registry must hold fusion::EmbeddedKernels()),
  // kDeviceError.
  static Result<WarpFusion> Create(cl::ProgramRegistry& registry, const TsdfVolume& key, const TsdfVolume& data,
                                   const WarpFusionOptions& options);

  const WarpFusionOptions& options() const { return options_; }

  // Per key (after the key volume and its graph change): brick candidates, per-voxel buffers sized
  // to the key's bricks in use, and the key voxels' skinning (skin_key_voxels).
  Status SetKey(const DeformationGraph& graph, const TsdfVolume& key);
  // Per frame: the warp and the per-node §8 residuals (#N values in [0, 1]; empty: all 0).
  Status SetWarp(const DeformationGraph& graph, const WarpField& warp, std::span<const float> node_residuals);

  // §8 residual of each of `num_vertices` warped key vertices (world frame): min over views, in
  // [0, 1], or 2 where no view saw the vertex. One read of #V floats.
  Result<std::vector<float>> VertexResiduals(const DeviceViews& views, const cl::Buffer<cl::Float4>& warped_vertices,
                                             const cl::Buffer<cl::Float4>& warped_normals, int num_vertices);
  // §10.3 pixel skinning of every view (level 0) from the warped key vertices and the key mesh's
  // skinning (#V int4 ids, float4 weights). Enqueue only.
  Status SkinPixels(const DeviceViews& views, const cl::Buffer<cl::Float4>& warped_vertices,
                    const cl::Buffer<cl::Float4>& warped_normals, int num_vertices,
                    const cl::Buffer<cl_int4>& vertex_nodes, const cl::Buffer<cl::Float4>& vertex_weights);
  // §10.2. Needs SetKey (same key volume), SetWarp and SkinPixels for these views.
  Status FuseKey(const DeviceViews& views, TsdfVolume* key, WarpFusionReport* report);
  // §11 into `data`, which the caller has Reset(). Uses FuseKey's warped voxels (call it first).
  Status WarpToData(const TsdfVolume& key, TsdfVolume* data, WarpFusionReport* report);

  // For tests: pixel skinning of view v (level 0, row-major), and the per-voxel state of the key
  // slots [0, key_bricks()) × 512 (skinning from SetKey, warp and normals from FuseKey).
  Result<std::vector<cl_int4>> DownloadPixelNodes(int view) const;
  // The pixel skinning of view v of the last SkinPixels (level 0, row-major), on the device.
  const cl::Buffer<cl_int4>& pixel_nodes(int view) const { return pixels_.at(view).nodes; }
  const cl::Buffer<cl::Float4>& pixel_weights(int view) const { return pixels_.at(view).weights; }
  int skinned_views() const { return static_cast<int>(pixels_.size()); }
  Result<std::vector<cl::Float4>> DownloadPixelWeights(int view) const;
  int key_bricks() const { return key_bricks_; }
  const cl::Buffer<cl::Float4>& voxel_warped() const { return voxel_warped_; }
  const cl::Buffer<cl::Float4>& voxel_normals() const { return voxel_normals_; }
  const cl::Buffer<cl_int4>& voxel_nodes() const { return voxel_nodes_; }
  const cl::Buffer<cl::Float4>& voxel_weights() const { return voxel_weights_; }

 private:
  cl::Context context_;
  WarpFusionOptions options_;
  ::cl::Kernel warp_nodes_, residuals_, zdepth_, zindex_, skin_pixels_, skin_voxels_, warp_voxels_, reset_replaced_,
      fuse_, warp_cubes_;
  int num_nodes_ = 0;
  float sigma_m_ = 0.016f;
  int key_bricks_ = 0;
  cl::Buffer<cl::Float4> nodes_;          // 4 per node
  cl::Buffer<cl::Float4> warped_nodes_;   // ĝ_k
  cl::Buffer<cl_float> node_residuals_;
  std::array<cl_float4, 3> global_{};
  cl::Buffer<cl_int> cand_offsets_, cand_nodes_;
  cl::Buffer<cl::Float4> voxel_warped_, voxel_normals_, voxel_weights_;
  cl::Buffer<cl_int4> voxel_nodes_;
  struct PixelSkin {
    cl::Buffer<cl_uint> zbuf;
    cl::Buffer<cl_int> zidx;
    cl::Buffer<cl_int4> nodes;
    cl::Buffer<cl::Float4> weights;
  };
  std::vector<PixelSkin> pixels_;
  cl::Buffer<cl_ulong> votes_;
  cl::Buffer<cl_int> cubes_, cube_count_;  // §11 cubes that pass the tests (mode 0's list)
  // Per listed cube, the data voxels mode 1 rasterised with their values (data voxel index, tsdf,
  // weight, colour as int bits; 2 per cube) and how many (−1: more than 2, mode 2 rasterises again).
  cl::Buffer<cl_int4> candidates_;
  cl::Buffer<cl_int> candidate_counts_;
};

}  // namespace holocap::fusion
