// Rigid (static-scene) TSDF integration of N views into the sparse two-level volume
// (algorithm.md §10.2 and §10.4 in their rigid form, §12 for the layout). Device program:
// fusion/kernels/integrate_volume.cl.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto integrator, fusion::VolumeIntegrator::Create(registry, volume));
//   fusion::IntegrateReport report;
//   HOLOCAP_RETURN_IF_ERROR(integrator.Integrate(views, {}, &volume, &report));
//   if (report.dropped_bricks > 0) { /* the pool is full: see TsdfVolume's policy */ }
//
// Per frame: Step A (allocate_bricks, one work-item per sampled depth pixel and view: every
// allocation_stride-th pixel in x and y, every second by default) walks the truncation band
// z ∈ [max(d − μ, 1 mm), d + μ] of the pixel's ray through the bricks (3-D DDA) and inserts every
// brick it touches (64-bit compare-and-swap on the key, pool slot from an
// atomic counter), building a duplicate-free visible list with a per-hash-entry frame stamp.
// compact_visible turns it into pool slots. The host then reads 8 counters once (the only host
// round trip of the frame: it sizes Step B and fills the report). Step B (observation_weights per
// pixel, then integrate_voxels over 8-voxel x-rows in float8 lanes, one launch each per view, views in order)
// updates every voxel of every visible brick:
//   sdf = d − z (projective, metres, d at the nearest pixel); skipped when sdf < −μ;
//   sdf > μ: tsdf = 1 with weight free_space_weight (free-space carving, §10.4: w = 0.5);
//   else tsdf = sdf/μ with weight (max(0, cos θ)/incidence_ref)² · (distance_ref_m/d)² (§10.4,
//   F4D's data-volume weight: θ between the pixel's normal and its viewing ray, 0.75 and 1.2 m);
//   pixels without a valid normal do not update the band; tsdf and colour are running weighted
//   averages, the weight capped at the volume's max_weight.
// The stride: a brick is 8 voxels (40 mm) wide and a pixel's footprint is 2–8 mm at 1–4 m, so
// neighbouring pixels' bands cross the same bricks; walking every second pixel costs a quarter of
// the walk and leaves out bricks that only odd pixels' bands clip at a corner (about 11 % of the
// bricks of an 8-view subject, none of its surface: MultiViewAccuracyTest.
// StridedAllocationKeepsTheSurfaceOfEveryPixelsWalk). Open3D's VoxelBlockGrid samples every 4th
// pixel at 4 points of the band. Stride 1 walks every pixel; holocap reconstruct uses it (at
// 320×288 depth stride 2 scored within the run-to-run spread of the demo take, not better).
// Only bricks touched by a band this frame are updated: bricks allocated earlier and now wholly in
// free space are not carved (as in voxel hashing).
#pragma once

#include "core/cl/buffer.h"
#include "core/cl/program_registry.h"
#include "core/status.h"
#include "fusion/device_views.h"
#include "fusion/tsdf_volume.h"

namespace holocap::fusion {

struct IntegrateOptions {
  float free_space_weight = 0.5f;  // weight of a free-space (sdf > μ) observation, §10.4
  float incidence_ref = 0.75f;     // cos θ that gives incidence factor 1, §10.4
  float distance_ref_m = 1.2f;     // depth that gives distance factor 1, §10.4
  // Step A walks the band of every `allocation_stride`-th pixel in x and y (1 to 4). See the
  // header comment for what a stride of 2 gives up.
  int allocation_stride = 2;
  // kInvalidArgument naming the field for a non-finite or out-of-range value.
  Status Validate() const;
};

struct IntegrateReport {
  int views = 0;               // views integrated (views without depth still count)
  int visible_bricks = 0;      // bricks touched by some truncation band this frame (unique)
  int allocated_bricks = 0;    // of them, newly allocated this frame
  int dropped_bricks = 0;      // of them, without a pool slot because the pool is full
  int probe_failures = 0;      // band samples whose brick found no hash slot in 64 probes
  int bricks_in_use = 0;       // after the frame
  int64_t dropped_total = 0;   // TsdfVolume::DroppedBricksTotal() after the frame
};

// Device state kept across frames (frame stamps, visible list); one per volume, reusable for any
// volume with the same hash size.
class VolumeIntegrator {
 public:
  // kNotFound when the registry lacks fusion::EmbeddedKernels(), kDeviceError otherwise.
  static Result<VolumeIntegrator> Create(cl::ProgramRegistry& registry, const TsdfVolume& volume);

  // Fuses every view of `views` (level 0: depth_m, normal, colour, world_T_depth) into `volume`.
  // Views without any valid depth change nothing. When the pool overflows, the bricks that fit are
  // integrated, report->dropped_bricks > 0 and a warning is logged (TsdfVolume's policy); the
  // return is still OK. Errors: kInvalidArgument (options, a view whose buffers do not match its
  // size, a volume with a different hash size), kDeviceError.
  Status Integrate(const DeviceViews& views, const IntegrateOptions& options, TsdfVolume* volume,
                   IntegrateReport* report);

 private:
  cl::Context context_;
  ::cl::Kernel allocate_;
  ::cl::Kernel compact_;
  ::cl::Kernel observe_;
  ::cl::Kernel integrate_;
  cl::Buffer<cl_int> stamps_;         // per hash entry: last frame that touched it
  cl::Buffer<cl_int> visible_;        // hash entries touched this frame
  cl::Buffer<cl_int> visible_slots_;  // their pool slots (compacted)
  cl::Buffer<cl_int> frame_counters_;  // 8 ints, see compact_visible in integrate_volume.cl
  cl::Buffer<cl_float2> observations_;  // per pixel (depth, band weight) of the view being fused
  int hash_slots_ = 0;
  int frame_ = 0;
};

// One-shot form: a fresh VolumeIntegrator for this call (the stamps buffer is allocated and
// filled each time; keep a VolumeIntegrator for a stream of frames). Same contract as Integrate.
Status IntegrateViews(cl::ProgramRegistry& registry, const DeviceViews& views, const IntegrateOptions& options,
                      TsdfVolume* volume, IntegrateReport* report);

}  // namespace holocap::fusion
