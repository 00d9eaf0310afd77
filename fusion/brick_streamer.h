// BrickStreamer: unbounded scans with a bounded device pool (issue #4 item 6; Kintinuous' rolling
// volume done with the sparse volume). Bricks whose centre lies farther than active_radius_m from
// the sensor are moved out of the device pool into a host store; bricks of the store that come
// back within the radius are moved back in. A brick allocated afresh on the device while its old
// copy waits in the store (a revisit between two passes) is merged voxel by voxel with the same
// weighted running average the integration uses, so no observation is lost:
//   tsdf = (t_a·w_a + t_b·w_b)/(w_a + w_b),  w = min(w_a + w_b, max_weight),  colour likewise.
//
// A pass runs when the pool is above high_water of its capacity, or when the sensor has moved
// reload_distance_m since the last pass while the store holds bricks (so a revisited region comes
// back within about that distance). A pass downloads the pool, splits it, resets the device volume
// and uploads the active bricks (one host round trip of the whole pool: a few hundred ms for 32k
// bricks on PoCL, so passes are rare by design). If the active bricks alone are above both
// high_water and low_water of the pool (a room that lies wholly within the radius), the pass keeps
// the nearest of them up to low_water and the farther ones wait on the host: the radius shrinks to
// what the pool holds, new surface still finds free slots, and the next pass waits for high water
// again instead of running every frame. The report says how many waited (not_fitted) and the
// radius kept (kept_radius_m); a warning is logged.
//
// The final mesh needs every brick: AllBricks() merges the store with the device pool.
//
// Example usage (once per frame, after integration):
//   fusion::BrickStreamer streamer({.active_radius_m = 4.0f});
//   fusion::BrickStreamReport report;
//   HOLOCAP_RETURN_IF_ERROR(streamer.Update(world_T_camera.translation(), &volume, &report));
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <unordered_map>

#include "core/status.h"
#include "fusion/tsdf_volume.h"

namespace holocap::fusion {

struct BrickStreamingOptions {
  float active_radius_m = 4.0f;    // bricks within this distance of the sensor stay on the device
  float high_water = 0.75f;        // pass when more than this fraction of the pool is in use
  float low_water = 0.6f;          // an active set above both marks is cut to this fill, nearest first
  float reload_distance_m = 0.5f;  // pass after this much sensor motion while the store holds bricks
  float focus_ahead_m = 2.0f;      // a cut keeps the bricks nearest this far along the optical axis
  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct BrickStreamReport {
  bool ran = false;          // a pass ran this call
  int streamed_out = 0;      // bricks moved device → host
  int streamed_in = 0;       // bricks moved host → device
  int merged = 0;            // bricks present on both sides, merged
  int not_fitted = 0;        // active bricks above the low-water fill, kept on the host
  double kept_radius_m = 0;  // when not_fitted > 0: the farthest brick centre kept on the device
  int device_bricks = 0;     // in the pool after the call
  int64_t host_bricks = 0;   // in the store after the call
  double ms = 0;             // time of the pass
};

class BrickStreamer {
 public:
  explicit BrickStreamer(const BrickStreamingOptions& options = {}) : options_(options) {}

  // See the header comment. Errors: kInvalidArgument (options, null volume), kDeviceError.
  Status Update(const Eigen::Vector3d& sensor_world, TsdfVolume* volume, BrickStreamReport* report);
  // The same, with a cut (active set above both marks) ranked by distance to the point
  // focus_ahead_m along the sensor's optical axis (+z), where the surface it sees lies, rather than
  // to the sensor: bricks in view at 3 m stay before bricks behind it at 1 m.
  Status Update(const Eigen::Isometry3d& world_T_sensor, TsdfVolume* volume, BrickStreamReport* report);

  // Runs a pass now, whatever the triggers say.
  Status Pass(const Eigen::Vector3d& sensor_world, TsdfVolume* volume, BrickStreamReport* report);

  // Every brick, device pool and host store merged (for the final mesh).
  Result<HostBricks> AllBricks(const TsdfVolume& volume) const;

  int64_t host_bricks() const { return static_cast<int64_t>(store_.coords.size()); }

 private:
  // `focus_world`: the point a cut ranks the active bricks by (the sensor, or ahead of it).
  Status Update(const Eigen::Vector3d& sensor_world, const Eigen::Vector3d& focus_world, TsdfVolume* volume,
                BrickStreamReport* report);
  Status Pass(const Eigen::Vector3d& sensor_world, const Eigen::Vector3d& focus_world, TsdfVolume* volume,
              BrickStreamReport* report);

  BrickStreamingOptions options_;
  HostBricks store_;
  std::unordered_map<int64_t, size_t> index_;  // BrickKey → brick index in store_
  Eigen::Vector3d last_pass_sensor_ = Eigen::Vector3d::Zero();
  bool passed_ = false;
};

// Voxel-wise weighted merge of brick `b` into brick `a` (512 voxels each), as the header says.
void MergeBrick(const Voxel* b, float max_weight, Voxel* a);

}  // namespace holocap::fusion
