// Pipeline: the one place that knows the stage order (style.md §3). `holocap scan` (rigid,
// KinectFusion / Kintinuous lineage) runs ProcessScanFrame per frame set; the non-rigid
// ProcessFrame of `holocap reconstruct` / `serve` arrives with the non-rigid issues.
//
// Scan frame flow, one moving sensor:
//   BuildViews(frame) → [frame 0: pose = rig.world_T_depth]
//                       [else: Raycast(model, last pose) → BuildRaycastPyramid → AlignRigid]
//   → tracking ok: IntegrateViews at the new pose;  lost: keep the last good pose, skip fusion,
//     track the next frame against the model from that pose (recovery).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto pipeline, Pipeline::CreateScan(*registry, reader->rig(), options));
//   for (...) HOLOCAP_ASSIGN_OR_RETURN(ScanFrameReport r, pipeline->ProcessScanFrame(set));
//   HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh mesh, pipeline->ExtractScanMesh());
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "calib/rig.h"
#include "capture/frame.h"
#include "core/config.h"
#include "core/mesh.h"
#include "core/trajectory.h"
#include "fusion/device_views.h"
#include "fusion/extract_mesh.h"
#include "fusion/integrate_volume.h"
#include "fusion/brick_streamer.h"
#include "fusion/raycast.h"
#include "fusion/tsdf_volume.h"
#include "solver/align_rigid.h"

namespace holocap::server {

struct ScanOptions {
  fusion::BuildViewsOptions views;
  fusion::TsdfVolumeOptions volume;
  fusion::IntegrateOptions integrate;
  fusion::RaycastOptions raycast;
  solver::AlignRigidOptions align;
  fusion::ExtractMeshOptions mesh;
  bool streaming = true;                  // move far bricks to the host and back (fusion/brick_streamer.h)
  fusion::BrickStreamingOptions stream;
  int sensor_index = 0;  // the moving sensor of the rig
  Status Validate() const;
};

// Reads a scan config (configs/pipeline/scan.yaml layout); absent keys keep their defaults.
// Errors name the file, line and key.
Result<ScanOptions> ParseScanOptions(const ConfigNode& root, const calib::Rig& rig);

enum class ScanFrameState { kTracked, kFirst, kLost, kMissing };
std::string_view ScanFrameStateName(ScanFrameState state);

struct ScanFrameReport {
  int64_t frame = 0;
  double timestamp_s = 0;
  ScanFrameState state = ScanFrameState::kMissing;
  std::string message;                       // why a frame was lost or missing
  std::map<std::string, double> stage_ms;    // views, raycast, track, integrate
  solver::AlignRigidReport align;            // when tracked or lost
  fusion::IntegrateReport integrate;         // when integrated
  fusion::BrickStreamReport stream;          // after integration, when streaming is on
  bool integrated = false;
  Transform world_T_sensor = Transform::Identity();
};

class Pipeline {
 public:
  // kInvalidArgument for options that fail Validate() or a sensor index outside the rig.
  static Result<std::unique_ptr<Pipeline>> CreateScan(cl::ProgramRegistry& registry, const calib::Rig& rig,
                                                      const ScanOptions& options);

  // One frame set of a rigid scan. A frame set without the scanned sensor's frame is reported as
  // kMissing; tracking failure is kLost (both are results, not errors). Errors: kDeviceError,
  // kResourceExhausted only when the pool is full and nothing could be integrated.
  Result<ScanFrameReport> ProcessScanFrame(const capture::FrameSet& frame_set, double timestamp_s);

  // The estimated trajectory: one pose per tracked (or first) frame.
  const std::vector<TimedPose>& trajectory() const { return trajectory_; }
  const fusion::TsdfVolume& volume() const { return volume_; }

  // Marching cubes over the whole scan: the device pool plus every brick streamed out to the host
  // (merged into one temporary volume sized to hold them all).
  Result<TriangleMesh> ExtractScanMesh();
  // Bricks waiting in the host store (streamed out of the pool).
  int64_t host_bricks() const { return streamer_.host_bricks(); }

 private:
  Pipeline(cl::ProgramRegistry& registry, const calib::Rig& rig, const ScanOptions& options,
           fusion::TsdfVolume volume, fusion::VolumeIntegrator integrator)
      : registry_(registry), rig_(rig), options_(options), volume_(std::move(volume)),
        integrator_(std::move(integrator)), streamer_(options.stream) {}

  cl::ProgramRegistry& registry_;
  calib::Rig rig_;
  ScanOptions options_;
  fusion::TsdfVolume volume_;
  fusion::VolumeIntegrator integrator_;
  fusion::BrickStreamer streamer_;
  fusion::DeviceViews views_;
  fusion::RaycastMaps model_;
  std::array<fusion::RaycastMaps, fusion::kPyramidLevels> model_pyramid_;
  bool has_model_ = false;
  Transform last_good_ = Transform::Identity();
  Transform velocity_ = Transform::Identity();  // last frame-to-frame motion (constant-velocity prediction)
  std::vector<TimedPose> trajectory_;
};

}  // namespace holocap::server
