#include "fusion/brick_streamer.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/elapsed.h"

namespace holocap::fusion {
namespace {

float Channel(uint32_t c, int k) { return static_cast<float>((c >> (8 * k)) & 255u); }

Eigen::Vector3d BrickCentre(const Eigen::Vector3i& b, double brick_m) {
  return (b.cast<double>() + Eigen::Vector3d::Constant(0.5)) * brick_m;
}

void Append(const HostBricks& from, size_t i, HostBricks* to) {
  to->coords.push_back(from.coords[i]);
  to->voxels.insert(to->voxels.end(), from.voxels.begin() + i * kBrickVoxels,
                    from.voxels.begin() + (i + 1) * kBrickVoxels);
}

}  // namespace

Status BrickStreamingOptions::Validate() const {
  if (!std::isfinite(active_radius_m) || !(active_radius_m > 0))
    return InvalidArgumentError(fmt::format(
        "streaming.active_radius_m = {}: must be a positive distance (at least the sensor's range, e.g. 4.0)",
        active_radius_m));
  if (!std::isfinite(high_water) || !(high_water > 0) || high_water > 1)
    return InvalidArgumentError(fmt::format("streaming.high_water = {}: must be in (0, 1] (e.g. 0.75)", high_water));
  if (!std::isfinite(low_water) || !(low_water > 0) || low_water > 1)
    return InvalidArgumentError(fmt::format(
        "streaming.low_water = {}: must be in (0, 1] (e.g. 0.6, below high_water so passes stay rare)", low_water));
  if (!std::isfinite(focus_ahead_m) || focus_ahead_m < 0)
    return InvalidArgumentError(fmt::format(
        "streaming.focus_ahead_m = {}: must be a distance >= 0 (e.g. 2.0; 0 ranks by distance to the sensor)",
        focus_ahead_m));
  if (!std::isfinite(reload_distance_m) || !(reload_distance_m > 0))
    return InvalidArgumentError(
        fmt::format("streaming.reload_distance_m = {}: must be a positive distance (e.g. 0.5)", reload_distance_m));
  return OkStatus();
}

void MergeBrick(const Voxel* b, float max_weight, Voxel* a) {
  for (int i = 0; i < kBrickVoxels; ++i) {
    Voxel& x = a[i];
    const Voxel& y = b[i];
    if (!(y.weight > 0)) continue;
    if (!(x.weight > 0)) {
      x = y;
      continue;
    }
    const float w = x.weight + y.weight;
    x.tsdf = (x.tsdf * x.weight + y.tsdf * y.weight) / w;
    const bool xc = (x.color >> 24) != 0u, yc = (y.color >> 24) != 0u;
    if (xc && yc) {
      uint32_t c = 255u << 24;
      for (int k = 0; k < 3; ++k) {
        const float v = (Channel(x.color, k) * x.weight + Channel(y.color, k) * y.weight) / w;
        c |= static_cast<uint32_t>(std::clamp(v + 0.5f, 0.0f, 255.0f)) << (8 * k);
      }
      x.color = c;
    } else if (yc) {
      x.color = y.color;
    }
    x.weight = std::min(w, max_weight);
  }
}

Status BrickStreamer::Update(const Eigen::Vector3d& sensor_world, TsdfVolume* volume, BrickStreamReport* report) {
  return Update(sensor_world, sensor_world, volume, report);
}

Status BrickStreamer::Update(const Eigen::Isometry3d& world_T_sensor, TsdfVolume* volume,
                             BrickStreamReport* report) {
  return Update(world_T_sensor.translation(), world_T_sensor * Eigen::Vector3d(0, 0, options_.focus_ahead_m), volume,
                report);
}

Status BrickStreamer::Update(const Eigen::Vector3d& sensor_world, const Eigen::Vector3d& focus_world,
                             TsdfVolume* volume, BrickStreamReport* report) {
  HOLOCAP_RETURN_IF_ERROR(options_.Validate());
  if (volume == nullptr) return InvalidArgumentError("BrickStreamer::Update: null volume");
  BrickStreamReport scratch;
  BrickStreamReport& r = report ? *report : scratch;
  r = BrickStreamReport{};
  HOLOCAP_ASSIGN_OR_RETURN(int used, volume->NumBricks());
  const bool full = used > options_.high_water * volume->options().max_bricks;
  const bool moved = !store_.coords.empty() && (!passed_ || (sensor_world - last_pass_sensor_).norm() >
                                                                    options_.reload_distance_m);
  if (!full && !moved) {
    r.device_bricks = used;
    r.host_bricks = host_bricks();
    return OkStatus();
  }
  return Pass(sensor_world, focus_world, volume, &r);
}

Status BrickStreamer::Pass(const Eigen::Vector3d& sensor_world, TsdfVolume* volume, BrickStreamReport* report) {
  return Pass(sensor_world, sensor_world, volume, report);
}

Status BrickStreamer::Pass(const Eigen::Vector3d& sensor_world, const Eigen::Vector3d& focus, TsdfVolume* volume,
                           BrickStreamReport* report) {
  HOLOCAP_RETURN_IF_ERROR(options_.Validate());
  if (volume == nullptr) return InvalidArgumentError("BrickStreamer::Pass: null volume");
  BrickStreamReport scratch;
  BrickStreamReport& r = report ? *report : scratch;
  r = BrickStreamReport{};
  r.ran = true;
  const auto t0 = std::chrono::steady_clock::now();
  const double brick_m = static_cast<double>(volume->options().voxel_m) * kBrickSize;
  const float max_weight = volume->options().max_weight;
  const double radius = options_.active_radius_m;
  HOLOCAP_ASSIGN_OR_RETURN(HostBricks device, volume->Download());

  // Split the pool: far bricks go to the store (merged with a stored copy if one exists), near ones
  // stay, merged with (and taking out) their stored copy.
  HostBricks active;
  std::vector<uint8_t> taken(store_.coords.size(), 0);
  for (size_t i = 0; i < device.coords.size(); ++i) {
    const int64_t key = BrickKey(device.coords[i]);
    const auto it = index_.find(key);
    const bool near = (BrickCentre(device.coords[i], brick_m) - sensor_world).norm() <= radius;
    if (near) {
      Append(device, i, &active);
      if (it != index_.end()) {
        MergeBrick(store_.voxels.data() + it->second * kBrickVoxels, max_weight,
                   active.voxels.data() + (active.coords.size() - 1) * kBrickVoxels);
        taken[it->second] = 1;
        ++r.merged;
      }
    } else {
      if (it != index_.end()) {
        MergeBrick(device.voxels.data() + i * kBrickVoxels, max_weight, store_.voxels.data() + it->second * kBrickVoxels);
        ++r.merged;
      } else {
        index_[key] = store_.coords.size();
        taken.push_back(0);
        Append(device, i, &store_);
      }
      ++r.streamed_out;
    }
  }
  // Stored bricks back within the radius come in.
  for (size_t j = 0; j < store_.coords.size(); ++j) {
    if (taken[j]) continue;
    if ((BrickCentre(store_.coords[j], brick_m) - sensor_world).norm() > radius) continue;
    Append(store_, j, &active);
    taken[j] = 1;
    ++r.streamed_in;
  }
  // An active set above high water would start the next pass at once (a whole-pool round trip every
  // frame) and, once over the pool, leave no slot for the bricks the sensor sees next. So above both
  // marks the nearest bricks are kept up to the low-water fill and the farther ones wait on the
  // host: the active radius shrinks to what the pool holds. Nothing is lost (the store merges them
  // back on a revisit, AllBricks for the mesh), and the report says how many.
  const size_t capacity = static_cast<size_t>(volume->options().max_bricks);
  const size_t high = static_cast<size_t>(static_cast<double>(options_.high_water) * capacity);
  const size_t keep = std::max<size_t>(1, static_cast<size_t>(static_cast<double>(options_.low_water) * capacity));
  if (active.coords.size() > high && active.coords.size() > keep) {
    // Keep the bricks nearest the focus on the device: a partial selection (only the keep-th
    // nearest needs to be in place), ties broken by brick key so that the cut does not depend on
    // the order the device handed the bricks over in.
    std::vector<std::pair<double, int64_t>> rank(active.coords.size());
    for (size_t i = 0; i < rank.size(); ++i)
      rank[i] = {(BrickCentre(active.coords[i], brick_m) - focus).squaredNorm(), BrickKey(active.coords[i])};
    std::vector<size_t> order(active.coords.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::nth_element(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(keep - 1), order.end(),
                     [&rank](size_t a, size_t b) { return rank[a] < rank[b]; });
    HostBricks kept;
    for (size_t k = 0; k < order.size(); ++k) {
      const size_t i = order[k];
      if (k < keep) {
        Append(active, i, &kept);
      } else {
        HostBricks one;
        Append(active, i, &one);
        const int64_t key = BrickKey(one.coords[0]);
        const auto it = index_.find(key);
        if (it != index_.end()) {
          // Its stored copy was merged into it (or it came from the store): replace the stored copy.
          std::copy(one.voxels.begin(), one.voxels.end(), store_.voxels.begin() + it->second * kBrickVoxels);
          taken[it->second] = 0;
        } else {
          index_[key] = store_.coords.size();
          taken.push_back(0);
          Append(one, 0, &store_);
        }
        ++r.not_fitted;
      }
    }
    r.kept_radius_m = (BrickCentre(active.coords[order[keep - 1]], brick_m) - focus).norm();
    active = std::move(kept);
    spdlog::warn("brick streaming: {} bricks within {} m are more than {:.0f} % of the {}-brick pool; the {} "
                 "nearest to the view (within {:.2f} m of it) stay on the device, {} farther wait on the host. "
                 "Raise fusion.max_bricks to keep more of the scene on the device.",
                 r.not_fitted + keep, radius, 100.0 * options_.high_water, capacity, keep, r.kept_radius_m,
                 r.not_fitted);
  }
  // Compact the store: drop the bricks now on the device.
  HostBricks kept_store;
  std::unordered_map<int64_t, size_t> kept_index;
  for (size_t j = 0; j < store_.coords.size(); ++j) {
    if (taken[j]) continue;
    kept_index[BrickKey(store_.coords[j])] = kept_store.coords.size();
    Append(store_, j, &kept_store);
  }
  store_ = std::move(kept_store);
  index_ = std::move(kept_index);

  HOLOCAP_RETURN_IF_ERROR(volume->Reset());
  HOLOCAP_RETURN_IF_ERROR(volume->Upload(active));
  r.device_bricks = static_cast<int>(active.coords.size());
  r.host_bricks = host_bricks();
  last_pass_sensor_ = sensor_world;
  passed_ = true;
  r.ms = MillisecondsSince(t0);
  return OkStatus();
}

Result<HostBricks> BrickStreamer::AllBricks(const TsdfVolume& volume) const {
  HOLOCAP_ASSIGN_OR_RETURN(HostBricks all, volume.Download());
  std::unordered_map<int64_t, size_t> index;
  for (size_t i = 0; i < all.coords.size(); ++i) index[BrickKey(all.coords[i])] = i;
  const float max_weight = volume.options().max_weight;
  for (size_t j = 0; j < store_.coords.size(); ++j) {
    const auto it = index.find(BrickKey(store_.coords[j]));
    if (it != index.end()) {
      MergeBrick(store_.voxels.data() + j * kBrickVoxels, max_weight, all.voxels.data() + it->second * kBrickVoxels);
    } else {
      Append(store_, j, &all);
    }
  }
  return all;
}

}  // namespace holocap::fusion
