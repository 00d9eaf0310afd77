#include "server/pipeline.h"
#include "server/stage_timer.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <chrono>

namespace holocap::server {

std::string_view ScanFrameStateName(ScanFrameState state) {
  switch (state) {
    case ScanFrameState::kTracked: return "tracked";
    case ScanFrameState::kFirst: return "first";
    case ScanFrameState::kLost: return "lost";
    case ScanFrameState::kMissing: return "missing";
  }
  return "unknown";
}

Status ScanOptions::Validate() const {
  HOLOCAP_RETURN_IF_ERROR(views.Validate());
  HOLOCAP_RETURN_IF_ERROR(volume.Validate());
  HOLOCAP_RETURN_IF_ERROR(integrate.Validate());
  HOLOCAP_RETURN_IF_ERROR(raycast.Validate());
  HOLOCAP_RETURN_IF_ERROR(align.Validate());
  HOLOCAP_RETURN_IF_ERROR(stream.Validate());
  if (sensor_index < 0) return InvalidArgumentError("scan: sensor index must be >= 0");
  return OkStatus();
}

Result<ScanOptions> ParseScanOptions(const ConfigNode& root, const calib::Rig& rig) {
  ScanOptions o;
  HOLOCAP_RETURN_IF_ERROR(root.CheckKnownKeys({"sensor", "fusion", "views", "tracking", "raycast", "streaming"}));
  if (root.Has("sensor")) {
    HOLOCAP_ASSIGN_OR_RETURN(std::string id, root.Get<std::string>("sensor"));
    o.sensor_index = rig.IndexOf(id);
    if (o.sensor_index < 0) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, root.Child("sensor"));
      return n.Error(fmt::format("no sensor '{}' in the rig", id), StatusCode::kNotFound);
    }
  }
  if (root.Has("fusion")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode f, root.Child("fusion"));
    HOLOCAP_RETURN_IF_ERROR(f.CheckKnownKeys({"voxel_m", "truncation_m", "max_weight", "max_bricks", "allocation_stride"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.voxel_m, f.GetOr<float>("voxel_m", o.volume.voxel_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.truncation_m, f.GetOr<float>("truncation_m", 5 * o.volume.voxel_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.max_weight, f.GetOr<float>("max_weight", o.volume.max_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.volume.max_bricks, f.GetOr<int>("max_bricks", o.volume.max_bricks));
    HOLOCAP_ASSIGN_OR_RETURN(o.integrate.allocation_stride,
                             f.GetOr<int>("allocation_stride", o.integrate.allocation_stride));
  }
  if (root.Has("views")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode v, root.Child("views"));
    HOLOCAP_RETURN_IF_ERROR(v.CheckKnownKeys({"bilateral", "use_masks"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.views.bilateral, v.GetOr<bool>("bilateral", o.views.bilateral));
    HOLOCAP_ASSIGN_OR_RETURN(o.views.use_masks, v.GetOr<bool>("use_masks", o.views.use_masks));
  }
  if (root.Has("tracking")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode t, root.Child("tracking"));
    HOLOCAP_RETURN_IF_ERROR(t.CheckKnownKeys({"iterations", "photometric_weight", "min_inliers", "min_eigenvalue_ratio"}));
    if (t.Has("iterations")) {
      HOLOCAP_ASSIGN_OR_RETURN(std::vector<int> it, t.Get<std::vector<int>>("iterations"));
      if (it.size() != o.align.iterations.size()) {
        HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, t.Child("iterations"));
        return n.Error(fmt::format("expected {} numbers (finest level first)", o.align.iterations.size()));
      }
      for (size_t i = 0; i < it.size(); ++i) o.align.iterations[i] = it[i];
    }
    HOLOCAP_ASSIGN_OR_RETURN(o.align.photometric_weight, t.GetOr<float>("photometric_weight", o.align.photometric_weight));
    HOLOCAP_ASSIGN_OR_RETURN(o.align.min_inliers, t.GetOr<int>("min_inliers", o.align.min_inliers));
    HOLOCAP_ASSIGN_OR_RETURN(o.align.min_eigenvalue_ratio,
                             t.GetOr<double>("min_eigenvalue_ratio", o.align.min_eigenvalue_ratio));
  }
  if (root.Has("raycast")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode r, root.Child("raycast"));
    HOLOCAP_RETURN_IF_ERROR(r.CheckKnownKeys({"min_depth_m", "max_depth_m"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.raycast.min_depth_m, r.GetOr<float>("min_depth_m", o.raycast.min_depth_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.raycast.max_depth_m, r.GetOr<float>("max_depth_m", o.raycast.max_depth_m));
  }
  if (root.Has("streaming")) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode st, root.Child("streaming"));
    HOLOCAP_RETURN_IF_ERROR(st.CheckKnownKeys({"enabled", "active_radius_m", "high_water", "low_water", "reload_distance_m", "focus_ahead_m"}));
    HOLOCAP_ASSIGN_OR_RETURN(o.streaming, st.GetOr<bool>("enabled", o.streaming));
    HOLOCAP_ASSIGN_OR_RETURN(o.stream.active_radius_m, st.GetOr<float>("active_radius_m", o.stream.active_radius_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.stream.high_water, st.GetOr<float>("high_water", o.stream.high_water));
    HOLOCAP_ASSIGN_OR_RETURN(o.stream.low_water, st.GetOr<float>("low_water", o.stream.low_water));
    HOLOCAP_ASSIGN_OR_RETURN(o.stream.focus_ahead_m, st.GetOr<float>("focus_ahead_m", o.stream.focus_ahead_m));
    HOLOCAP_ASSIGN_OR_RETURN(o.stream.reload_distance_m,
                             st.GetOr<float>("reload_distance_m", o.stream.reload_distance_m));
  }
  HOLOCAP_RETURN_IF_ERROR(root.Locate(o.Validate()));
  return o;
}

Result<std::unique_ptr<Pipeline>> Pipeline::CreateScan(cl::ProgramRegistry& registry, const calib::Rig& rig,
                                                       const ScanOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  HOLOCAP_RETURN_IF_ERROR(rig.Validate());
  if (options.sensor_index >= static_cast<int>(rig.sensors.size()))
    return InvalidArgumentError(fmt::format("scan: sensor index {} but the rig has {} sensors", options.sensor_index,
                                            rig.sensors.size()));
  HOLOCAP_ASSIGN_OR_RETURN(fusion::TsdfVolume volume, fusion::TsdfVolume::Create(registry, options.volume));
  HOLOCAP_ASSIGN_OR_RETURN(fusion::VolumeIntegrator integrator, fusion::VolumeIntegrator::Create(registry, volume));
  std::unique_ptr<Pipeline> p(new Pipeline(registry, rig, options, std::move(volume), std::move(integrator)));
  p->last_good_ = rig.sensors[options.sensor_index].world_T_depth;
  return p;
}

Result<ScanFrameReport> Pipeline::ProcessScanFrame(const capture::FrameSet& frame_set, double timestamp_s) {
  ScanFrameReport report;
  report.frame = frame_set.index;
  report.timestamp_s = timestamp_s;
  report.world_T_sensor = last_good_;
  const capture::Frame* frame = frame_set.ForSensor(options_.sensor_index);
  if (frame == nullptr) {
    report.state = ScanFrameState::kMissing;
    report.message = fmt::format("no frame from sensor '{}'", rig_.sensors[options_.sensor_index].id);
    return report;
  }
  capture::FrameSet single;
  single.index = frame_set.index;
  single.rig_time_ns = frame_set.rig_time_ns;
  single.frames.push_back(*frame);

  const cl::Context& ctx = registry_.context();
  StageTimer timer(ctx, &report.stage_ms);
  HOLOCAP_RETURN_IF_ERROR(fusion::BuildViews(registry_, single, rig_, options_.views, &views_));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("views"));
  if (views_.views.empty()) return InternalError("BuildViews produced no view for a present frame");
  fusion::DeviceView& view = views_.views[0];

  Transform pose = last_good_;
  if (!has_model_) {
    report.state = ScanFrameState::kFirst;
  } else {
    HOLOCAP_RETURN_IF_ERROR(
        fusion::Raycast(registry_, volume_, view.levels[0].camera, last_good_, options_.raycast, &model_));
    HOLOCAP_RETURN_IF_ERROR(fusion::BuildRaycastPyramid(registry_, model_, {}, &model_pyramid_));
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("raycast"));
    // Constant-velocity prediction from the model's pose.
    pose = last_good_ * velocity_;
    HOLOCAP_RETURN_IF_ERROR(
        solver::AlignRigid(registry_, view.levels, model_pyramid_, options_.align, &pose, &report.align));
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("track"));
    if (report.align.state != solver::TrackingState::kOk || !pose.matrix().allFinite()) {
      report.state = ScanFrameState::kLost;
      report.message = report.align.message.empty() ? "tracking lost" : report.align.message;
      velocity_ = Transform::Identity();
      return report;  // keep last_good_: the next frame is tracked from it (recovery)
    }
    report.state = ScanFrameState::kTracked;
    // The device pose is float: project its rotation back onto SO(3) so errors do not accumulate.
    pose.linear() = Eigen::Quaterniond(pose.linear()).normalized().toRotationMatrix();
    velocity_ = last_good_.inverse() * pose;
  }

  view.world_T_depth = pose;
  HOLOCAP_RETURN_IF_ERROR(integrator_.Integrate(views_, options_.integrate, &volume_, &report.integrate));
  HOLOCAP_RETURN_IF_ERROR(timer.Mark("integrate"));
  report.integrated = true;
  if (!has_model_ && report.integrate.bricks_in_use == 0) {
    // Nothing to track against yet (e.g. an all-zero depth frame): try the next frame as the first.
    report.state = ScanFrameState::kLost;
    report.message = "no valid depth to start the model from";
    return report;
  }
  if (report.integrate.dropped_bricks > 0)
    spdlog::warn("frame {}: TSDF brick pool full, {} bricks not allocated ({} in use); raise fusion.max_bricks",
                 frame_set.index, report.integrate.dropped_bricks, report.integrate.bricks_in_use);
  if (options_.streaming) {
    HOLOCAP_RETURN_IF_ERROR(streamer_.Update(pose, &volume_, &report.stream));
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("stream"));
    if (report.stream.ran)
      spdlog::info("frame {}: brick streaming: {} out, {} in, {} merged; {} on the device, {} on the host ({:.0f} ms)",
                   frame_set.index, report.stream.streamed_out, report.stream.streamed_in, report.stream.merged,
                   report.stream.device_bricks, report.stream.host_bricks, report.stream.ms);
  }
  has_model_ = true;
  last_good_ = pose;
  report.world_T_sensor = pose;
  trajectory_.push_back({timestamp_s, pose});
  return report;
}

Result<TriangleMesh> Pipeline::ExtractScanMesh() {
  if (streamer_.host_bricks() == 0) return fusion::ExtractMesh(registry_, volume_, options_.mesh);
  HOLOCAP_ASSIGN_OR_RETURN(fusion::HostBricks all, streamer_.AllBricks(volume_));
  fusion::TsdfVolumeOptions o = options_.volume;
  o.max_bricks = static_cast<int>(all.coords.size()) + 1;
  o.hash_slots = 0;
  HOLOCAP_ASSIGN_OR_RETURN(fusion::TsdfVolume whole, fusion::TsdfVolume::Create(registry_, o));
  HOLOCAP_RETURN_IF_ERROR(whole.Upload(all));
  return fusion::ExtractMesh(registry_, whole, options_.mesh);
}

}  // namespace holocap::server
