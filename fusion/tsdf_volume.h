// TsdfVolume: the sparse two-level TSDF (algorithm.md §12) on the OpenCL device. 8³-voxel bricks
// are allocated on demand from the depth maps into a bounded pool, found through a device hash
// table (layout in fusion/kernels/tsdf_common.clh). Memory grows with the observed surface.
//
// Pool policy when full: allocation stops for the bricks that do not fit, integration continues
// into every brick already allocated, and the drop is reported loudly (IntegrateReport,
// a warning per frame, and TsdfVolume::dropped_bricks_total()); nothing stops silently. Callers
// that cannot accept a degraded volume treat dropped > 0 as kResourceExhausted.
#pragma once

#include <cstdint>
#include <vector>

#include "core/cl/buffer.h"
#include "core/cl/program_registry.h"
#include "core/se3.h"

namespace holocap::fusion {

// Host twin of brick_key()/brick_hash() in tsdf_common.clh.
int64_t BrickKey(const Eigen::Vector3i& brick);
uint32_t BrickHash(const Eigen::Vector3i& brick, int hash_mask);
inline constexpr int kBrickSize = 8;
inline constexpr int kBrickVoxels = 512;
inline constexpr int64_t kHashEmptyKey = -1;
inline constexpr int kHashMaxProbes = 64;

struct TsdfVolumeOptions {
  float voxel_m = 0.005f;        // 5 mm (algorithm.md §12)
  float truncation_m = 0.025f;   // μ ≈ 5 voxels
  float max_weight = 128.0f;     // running-average cap
  // The colour's running average weighs its old value by min(W, color_max_weight), so colour
  // follows the latest observations once W passes it: (c·min(W, C) + c_obs·w) / (min(W, C) + w).
  // Equal to max_weight (the default), colour averages like the TSDF; a moving subject wants
  // less (the reconstruct default, server/pipeline.h).
  float color_max_weight = 128.0f;
  int max_bricks = 32768;        // pool capacity: 32768 bricks × 512 voxels × 12 B = 192 MiB
  int hash_slots = 0;            // 0: the next power of two ≥ 2 × max_bricks
  Status Validate() const;
};

// Host twins of the device structs in tsdf_common.clh.
struct Voxel {
  float tsdf;
  float weight;
  uint32_t color;  // 0xAABBGGRR
};
static_assert(sizeof(Voxel) == 12, "must match Voxel in tsdf_common.clh");

struct VolumeParams {
  cl_float voxel_m, truncation_m, max_weight;
  cl_int capacity, hash_mask;
  cl_float color_max_weight;
  cl_int pad1, pad2;
};
static_assert(sizeof(VolumeParams) == 32, "must match VolumeParams in tsdf_common.clh");

// Bricks copied to the host: coordinates and their 512 voxels each (x fastest, then y, then z).
struct HostBricks {
  std::vector<Eigen::Vector3i> coords;
  std::vector<Voxel> voxels;  // coords.size() × 512
};

class TsdfVolume {
 public:
  // Allocates the pool and hash table. kInvalidArgument for bad options, kDeviceError when the
  // device cannot hold the pool (the message gives the bytes needed).
  static Result<TsdfVolume> Create(cl::ProgramRegistry& registry, const TsdfVolumeOptions& options);

  const TsdfVolumeOptions& options() const { return options_; }
  const VolumeParams& params() const { return params_; }

  // Device state (see tsdf_common.clh).
  const cl::Buffer<cl_long>& hash_keys() const { return hash_keys_; }
  const cl::Buffer<cl_int>& hash_values() const { return hash_values_; }
  const cl::Buffer<Voxel>& voxels() const { return voxels_; }
  const cl::Buffer<cl_int>& brick_coords() const { return brick_coords_; }  // 4 ints per pool slot
  const cl::Buffer<cl_int>& counters() const { return counters_; }  // [0] bricks used, [1] dropped
  const cl::Buffer<VolumeParams>& params_buffer() const { return params_buffer_; }

  // Empties the volume (device-side fills, no host transfer of the pool).
  Status Reset();
  // The same, but resets only the voxels of the pool slots in use (reads one counter first): the
  // per-frame reset of a volume rebuilt every frame (the non-rigid data volume).
  Status Clear();
  // Bricks in use (reads one int from the device: not for use inside a solver iteration).
  Result<int> NumBricks() const;
  // Total bricks that could not be allocated because the pool was full, since Reset().
  Result<int64_t> DroppedBricksTotal() const;

  // Copies every allocated brick to the host (tests, references, streaming, meshing on the host).
  Result<HostBricks> Download() const;
  // Inserts (or overwrites) bricks from the host: hash insertion happens on the host over a copy
  // of the table, then the table and the voxels go back. For tests and for streaming bricks back
  // in; kResourceExhausted when the pool cannot hold them (nothing is changed then).
  Status Upload(const HostBricks& bricks);

 private:
  cl::Context context_;
  TsdfVolumeOptions options_;
  VolumeParams params_{};
  cl::Buffer<cl_long> hash_keys_;
  cl::Buffer<cl_int> hash_values_;
  cl::Buffer<Voxel> voxels_;
  cl::Buffer<cl_int> brick_coords_;
  cl::Buffer<cl_int> counters_;
  cl::Buffer<VolumeParams> params_buffer_;
  ::cl::Kernel reset_voxels_;
};

}  // namespace holocap::fusion
