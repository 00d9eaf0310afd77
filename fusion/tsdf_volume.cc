#include "fusion/tsdf_volume.h"

#include <fmt/format.h>

#include "core/cl/cl_status.h"
#include "core/cl/enqueue.h"

#include <cmath>

namespace holocap::fusion {

namespace {
constexpr int64_t kBias = 1 << 20;

int NextPowerOfTwo(int64_t v) {
  int64_t p = 1;
  while (p < v) p <<= 1;
  return static_cast<int>(p);
}
}  // namespace

int64_t BrickKey(const Eigen::Vector3i& b) {
  return ((static_cast<int64_t>(b.x()) + kBias) << 42) | ((static_cast<int64_t>(b.y()) + kBias) << 21) |
         (static_cast<int64_t>(b.z()) + kBias);
}

uint32_t BrickHash(const Eigen::Vector3i& b, int hash_mask) {
  return ((static_cast<uint32_t>(b.x()) * 73856093u) ^ (static_cast<uint32_t>(b.y()) * 19349669u) ^
          (static_cast<uint32_t>(b.z()) * 83492791u)) &
         static_cast<uint32_t>(hash_mask);
}

Status TsdfVolumeOptions::Validate() const {
  if (!(voxel_m > 0) || !std::isfinite(voxel_m))
    return InvalidArgumentError(fmt::format("fusion.voxel_m = {}: must be a positive length in metres", voxel_m));
  if (!(truncation_m >= voxel_m))
    return InvalidArgumentError(fmt::format("fusion.truncation_m = {}: must be at least one voxel ({} m)",
                                            truncation_m, voxel_m));
  if (!(max_weight > 0)) return InvalidArgumentError("fusion.max_weight must be positive");
  if (!(color_max_weight > 0) || !std::isfinite(color_max_weight))
    return InvalidArgumentError(fmt::format(
        "fusion.color_max_weight = {}: must be positive (equal to fusion.max_weight to average colour like the TSDF)",
        color_max_weight));
  if (max_bricks <= 0 || max_bricks > (1 << 24))
    return InvalidArgumentError(fmt::format("fusion.max_bricks = {}: must be in [1, 16777216]", max_bricks));
  if (hash_slots != 0 && (hash_slots < max_bricks || (hash_slots & (hash_slots - 1)) != 0))
    return InvalidArgumentError(fmt::format("fusion.hash_slots = {}: must be a power of two >= max_bricks", hash_slots));
  return OkStatus();
}

Result<TsdfVolume> TsdfVolume::Create(cl::ProgramRegistry& registry, const TsdfVolumeOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  TsdfVolume v;
  v.context_ = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(v.reset_voxels_, registry.GetKernel("tsdf_volume", "reset_voxels", {}));
  v.options_ = options;
  const int slots = options.hash_slots ? options.hash_slots : NextPowerOfTwo(2 * int64_t{options.max_bricks});
  v.params_ = {options.voxel_m,    options.truncation_m, options.max_weight, options.max_bricks,
               slots - 1,          options.color_max_weight, 0, 0};
  const size_t voxel_count = static_cast<size_t>(options.max_bricks) * kBrickVoxels;
  auto need = [&](Status s) {
    return s.WithContext(fmt::format("TSDF pool of {} bricks needs {:.1f} MiB of device memory; lower fusion.max_bricks",
                                     options.max_bricks, voxel_count * sizeof(Voxel) / 1048576.0));
  };
  auto keys = cl::Buffer<cl_long>::Create(v.context_, slots);
  if (!keys.ok()) return need(keys.status());
  v.hash_keys_ = *keys;
  auto values = cl::Buffer<cl_int>::Create(v.context_, slots);
  if (!values.ok()) return need(values.status());
  v.hash_values_ = *values;
  auto voxels = cl::Buffer<Voxel>::Create(v.context_, voxel_count);
  if (!voxels.ok()) return need(voxels.status());
  v.voxels_ = *voxels;
  auto coords = cl::Buffer<cl_int>::Create(v.context_, static_cast<size_t>(options.max_bricks) * 4);
  if (!coords.ok()) return need(coords.status());
  v.brick_coords_ = *coords;
  HOLOCAP_ASSIGN_OR_RETURN(v.counters_, cl::Buffer<cl_int>::Create(v.context_, 4));
  HOLOCAP_ASSIGN_OR_RETURN(v.params_buffer_, cl::Buffer<VolumeParams>::Create(v.context_, 1, CL_MEM_READ_ONLY));
  HOLOCAP_RETURN_IF_ERROR(v.params_buffer_.Write(v.context_, std::span<const VolumeParams>(&v.params_, 1)));
  HOLOCAP_RETURN_IF_ERROR(v.Reset());
  return v;
}

Status TsdfVolume::Reset() {
  HOLOCAP_RETURN_IF_ERROR(hash_keys_.Fill(context_, static_cast<cl_long>(kHashEmptyKey)));
  HOLOCAP_RETURN_IF_ERROR(hash_values_.Fill(context_, -1));
  ::cl::Kernel k = reset_voxels_;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(0, voxels_.get())));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(1, static_cast<cl_int>(voxels_.count()))));
  HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, k, voxels_.count()));
  HOLOCAP_RETURN_IF_ERROR(counters_.Fill(context_, 0));
  return OkStatus();
}

Status TsdfVolume::Clear() {
  HOLOCAP_ASSIGN_OR_RETURN(const int used, NumBricks());
  HOLOCAP_RETURN_IF_ERROR(hash_keys_.Fill(context_, static_cast<cl_long>(kHashEmptyKey)));
  HOLOCAP_RETURN_IF_ERROR(hash_values_.Fill(context_, -1));
  if (used > 0) {
    const size_t n = static_cast<size_t>(used) * kBrickVoxels;
    ::cl::Kernel k = reset_voxels_;
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(0, voxels_.get())));
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(k.setArg(1, static_cast<cl_int>(n))));
    HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, k, n));
  }
  HOLOCAP_RETURN_IF_ERROR(counters_.Fill(context_, 0));
  return OkStatus();
}

Result<int> TsdfVolume::NumBricks() const {
  cl_int c[4];
  HOLOCAP_RETURN_IF_ERROR(counters_.Read(context_, std::span<cl_int>(c, 4)));
  return std::min<int>(c[0], options_.max_bricks);
}

Result<int64_t> TsdfVolume::DroppedBricksTotal() const {
  cl_int c[4];
  HOLOCAP_RETURN_IF_ERROR(counters_.Read(context_, std::span<cl_int>(c, 4)));
  return int64_t{c[1]};
}

Result<HostBricks> TsdfVolume::Download() const {
  HOLOCAP_ASSIGN_OR_RETURN(int n, NumBricks());
  HostBricks out;
  if (n == 0) return out;
  std::vector<cl_int> coords(static_cast<size_t>(n) * 4);
  HOLOCAP_RETURN_IF_ERROR(brick_coords_.Read(context_, coords));
  out.coords.resize(n);
  for (int i = 0; i < n; ++i) out.coords[i] = {coords[4 * i], coords[4 * i + 1], coords[4 * i + 2]};
  out.voxels.resize(static_cast<size_t>(n) * kBrickVoxels);
  HOLOCAP_RETURN_IF_ERROR(voxels_.Read(context_, out.voxels));
  return out;
}

Status TsdfVolume::Upload(const HostBricks& bricks) {
  if (bricks.voxels.size() != bricks.coords.size() * kBrickVoxels)
    return InvalidArgumentError("TsdfVolume::Upload: voxels must hold 512 per brick");
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_long> keys, hash_keys_.Download(context_));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_int> values, hash_values_.Download(context_));
  cl_int counters[4];
  HOLOCAP_RETURN_IF_ERROR(counters_.Read(context_, std::span<cl_int>(counters, 4)));
  int used = std::min(counters[0], options_.max_bricks);
  const int mask = params_.hash_mask;
  std::vector<int> slot_of(bricks.coords.size());
  for (size_t i = 0; i < bricks.coords.size(); ++i) {
    const int64_t key = BrickKey(bricks.coords[i]);
    uint32_t h = BrickHash(bricks.coords[i], mask);
    int found = -1;
    for (int probe = 0; probe < kHashMaxProbes; ++probe, h = (h + 1) & static_cast<uint32_t>(mask)) {
      if (keys[h] == key) {
        found = values[h];
        break;
      }
      if (keys[h] == kHashEmptyKey) {
        if (used >= options_.max_bricks)
          return ResourceExhaustedError(fmt::format("TSDF brick pool full ({} bricks); nothing uploaded", used));
        keys[h] = key;
        values[h] = found = used++;
        break;
      }
    }
    if (found < 0)
      return ResourceExhaustedError("TSDF hash table: no free slot within 64 probes; raise fusion.hash_slots");
    slot_of[i] = found;
  }
  HOLOCAP_RETURN_IF_ERROR(hash_keys_.Write(context_, keys));
  HOLOCAP_RETURN_IF_ERROR(hash_values_.Write(context_, values));
  // New bricks take consecutive slots (the usual case after Reset(), as in streaming): one write
  // for the coordinates and one for the voxels.
  bool consecutive = !slot_of.empty();
  for (size_t i = 1; i < slot_of.size() && consecutive; ++i) consecutive = slot_of[i] == slot_of[0] + static_cast<int>(i);
  if (consecutive) {
    std::vector<cl_int> c(bricks.coords.size() * 4);
    for (size_t i = 0; i < bricks.coords.size(); ++i) {
      c[4 * i + 0] = bricks.coords[i].x();
      c[4 * i + 1] = bricks.coords[i].y();
      c[4 * i + 2] = bricks.coords[i].z();
      c[4 * i + 3] = 0;
    }
    HOLOCAP_RETURN_IF_ERROR(brick_coords_.Write(context_, std::span<const cl_int>(c), static_cast<size_t>(slot_of[0]) * 4));
    HOLOCAP_RETURN_IF_ERROR(voxels_.Write(context_, std::span<const Voxel>(bricks.voxels),
                                          static_cast<size_t>(slot_of[0]) * kBrickVoxels));
  }
  for (size_t i = 0; i < bricks.coords.size() && !consecutive; ++i) {
    const cl_int c[4] = {bricks.coords[i].x(), bricks.coords[i].y(), bricks.coords[i].z(), 0};
    HOLOCAP_RETURN_IF_ERROR(brick_coords_.Write(context_, std::span<const cl_int>(c, 4), static_cast<size_t>(slot_of[i]) * 4));
    HOLOCAP_RETURN_IF_ERROR(voxels_.Write(
        context_, std::span<const Voxel>(bricks.voxels.data() + i * kBrickVoxels, kBrickVoxels),
        static_cast<size_t>(slot_of[i]) * kBrickVoxels));
  }
  counters[0] = used;
  return counters_.Write(context_, std::span<const cl_int>(counters, 1));
}

}  // namespace holocap::fusion
