// Pipeline: the one place that knows the stage order (style.md §3). `holocap scan` (rigid,
// KinectFusion / Kintinuous lineage) runs ProcessScanFrame per frame set; `holocap reconstruct`
// (non-rigid, Motion2Fusion lineage; later also `serve`) runs ProcessFrame.
//
// Scan frame flow, one moving sensor:
//   BuildViews(frame) → [frame 0: pose = rig.world_T_depth]
//                       [else: Raycast(model, last pose) → BuildRaycastPyramid → AlignRigid]
//   → tracking ok: IntegrateViews at the new pose;  lost: keep the last good pose, skip fusion,
//     track the next frame against the model from that pose (recovery).
//
// Non-rigid frame flow, all views of a frame set (algorithm.md §1, §10, §11):
//   BuildViews → [no key: the key volume ← IntegrateViews (rigid), key mesh ← ExtractMesh,
//                 graph ← BuildDeformationGraph + heat skinning, warp ← identity; output = key mesh]
//   → TrackNonRigid (rigid pre-alignment, forward, backward, final; from the last warp)
//   → WarpMesh + VertexResiduals (§8) → alignment error = fraction of observed key vertices with
//     residual ≥ 0.7; node residuals
//   → SkinPixels (§10.3) → FuseKey (§10.2, same-surface test) → data volume ← WarpToData (§11)
//     + IntegrateViews (current depth) → output = ExtractMesh(data)
//   → key-frame policy: error ≥ rekey_error (DEGRADED): the data volume becomes the key volume;
//     tracking failed or error ≥ lost_error (LOST): the output is the current depth alone and the
//     key is re-initialised from it; the next frame, tracked against that key, reports REINIT.
//   → output stage (output_stage.h) on whichever mesh is the output: the photometric refinement
//     (refine.*), SimplifyMesh to output.max_triangles, then the per-triangle atlas from this
//     frame's views (§14).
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
#include "fusion/detail_layer.h"
#include "fusion/device_views.h"
#include "fusion/extract_mesh.h"
#include "fusion/integrate_volume.h"
#include "fusion/brick_streamer.h"
#include "fusion/raycast.h"
#include "fusion/tsdf_volume.h"
#include "fusion/warp_volume.h"
#include "server/output_stage.h"
#include "solver/align_rigid.h"
#include "solver/build_graph.h"
#include "solver/learned_correspondence_source.h"
#include "solver/non_rigid_matching.h"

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

// `holocap reconstruct` (configs/pipeline/reconstruct.yaml).
struct ReconstructOptions {
  fusion::BuildViewsOptions views;
  // Key and data volumes alike. Colour follows the last observations (about one frame of views):
  // with the TSDF's own cap the vertex colour of CesiumMan's walk fell from 28.6 to 24.0 dB on
  // held-out views over 10 frames, the key's colour averaging misaligned frames (docs/benchmarks.md).
  fusion::TsdfVolumeOptions volume{.color_max_weight = 0.5f, .max_bricks = 16384};
  // Every pixel's band. On the small rig's 320×288 depth (8 mm pixels at 2 m) every 2nd pixel scored
  // within the run-to-run spread of the demo take (completeness 90.38–90.80 % against 90.46–91.09 %,
  // mean 1.746–1.765 against 1.711–1.742 mm) but not better, so the pipeline keeps the exact walk
  // (docs/benchmarks.md, "fusion").
  fusion::IntegrateOptions integrate{.allocation_stride = 1};
  fusion::WarpFusionOptions warp;
  fusion::ExtractMeshOptions mesh;
  solver::BuildGraphOptions graph;
  bool heat_skinning = true;          // §9; false: Euclidean skinning only
  // The source's pairs weigh source_weight × their confidence (the learned source's 1 − ratio,
  // 0.38 on average at ratio 0.7 on the fast take) × corr_weight. 3, with the learned source's ratio
  // test at 0.85 instead of the 0.7 its training tool scores precision at: on the full-rig fast
  // take the mean and p95 error fall by 39 % against no source, against 14 % at weight 1, ratio 0.7
  // and no filter. 0.95 gains 2 % more there but costs the slow CesiumMan walk 3 % (docs/benchmarks.md).
  // The source is queried once per frame (refresh_source off): re-querying before each forward
  // iteration cost two more matches and changed nothing on the fast takes (docs/benchmarks.md).
  solver::MatchingOptions matching{.refresh_source = false, .source_weight = 3.0f};
  // The learned source by default (issue #11), its matches through the pairwise-consistency filter
  // (radius 15 cm, 1.5 cm + 5 %): held-out precision at ratio 0.85 0.935 / 0.911 at 1 084 / 218 pairs
  // per frame (armadillo fast swing / Fox) against 0.721 / 0.656 without it (docs/benchmarks.md,
  // "learned correspondences").
  std::string correspondences = "learned";  // solver::MakeCorrespondenceSource
  solver::LearnedMatchOptions learned{.ratio = 0.85f,
                                      .consistency_radius_m = 0.15f,
                                      .consistency_tol_m = 0.015f,
                                      .consistency_rel = 0.05f};
  int solver_vertex_stride = 6;       // every n-th key-mesh vertex enters the solve (docs/benchmarks.md)
  // Key-frame policy (§10.1 [proposal]): fraction of the observed warped key vertices whose §8
  // residual reaches warp.replace_residual.
  float rekey_error = 0.15f;          // ≥: DEGRADED, the data volume becomes the new key
  float lost_error = 0.5f;            // ≥: LOST, re-initialise from the current depth
  int min_key_vertices = 200;         // a key mesh smaller than this cannot be tracked
  // Output stage (output_stage.h), after the mesh: the key mesh is never simplified.
  // `holocap reconstruct` sets output.texture for --format glb|obj.
  OutputOptions output;
  // The 2.5D detail layer (§13, fusion/detail_layer.h) superimposed on the output mesh; the key
  // mesh stays the volume's. `holocap reconstruct --detail on|off`. Off by default: on the
  // simulated takes it does not yet meet issue #12's targets (docs/benchmarks.md).
  bool detail = false;
  fusion::DetailLayerOptions detail_layer;
  Status Validate() const;
};

// Reads a reconstruct config; absent keys keep their defaults. Errors name the file, line and key.
Result<ReconstructOptions> ParseReconstructOptions(const ConfigNode& root);

enum class TrackingState { kOk, kDegraded, kLost, kReinit };
std::string_view TrackingStateName(TrackingState state);

struct FrameReport {
  int64_t frame = 0;
  double timestamp_s = 0;
  TrackingState tracking = TrackingState::kOk;
  std::string key_event;          // "", "init", "rekey" or "reinit"
  std::string message;            // why tracking was lost
  std::map<std::string, double> stage_ms;  // views, track, residuals, fuse, warp, blend, mesh, key,
                                           // refine, simplify, atlas
  solver::MatchingReport matching;         // when tracked
  double alignment_error = 0;     // fraction of observed key vertices with residual ≥ replace_residual
  double mean_residual = 0;       // mean §8 residual of the observed key vertices
  int observed_vertices = 0;
  int key_vertices = 0;           // of the key mesh the frame was tracked against
  int nodes = 0;
  fusion::WarpFusionReport warp;
  fusion::IntegrateReport integrate;  // the current depth into the data (or new key) volume
  fusion::DetailReport detail;        // when the detail layer is on
  atlas::RefineReport refine;         // the output mesh's photometric refinement (when on)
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

  // Non-rigid reconstruction. Errors: kInvalidArgument (options), kUnavailable (device
  // extensions), kDeviceError.
  static Result<std::unique_ptr<Pipeline>> CreateReconstruct(cl::ProgramRegistry& registry, const calib::Rig& rig,
                                                             const ReconstructOptions& options);
  // One frame set: its output mesh (world frame, per-vertex colour and normals) in *mesh.
  // Tracking failures are report states, not errors; a frame set without any valid depth is
  // kInvalidArgument (the caller reports the frame as skipped). Errors: kDeviceError,
  // kResourceExhausted (a key mesh whose graph exceeds the node budget at every spacing).
  Result<FrameReport> ProcessFrame(const capture::FrameSet& frame_set, double timestamp_s, TriangleMesh* mesh);

  ~Pipeline();

 private:
  struct NonRigidState;
  Result<FrameReport> TrackAndFuse(const capture::FrameSet& frame_set, double timestamp_s, TriangleMesh* mesh);
  Status InitKey(const capture::FrameSet& frame_set, FrameReport* report, TriangleMesh* mesh);
  Status SetKeyFromMesh(TriangleMesh key_mesh, FrameReport* report);
  // The detail layer's update on this frame's coarse mesh, with the frame's motion when tracked
  // (null on a key (re-)initialisation).
  Status UpdateDetail(const TriangleMesh& mesh, const fusion::WarpField* warp, FrameReport* report);

  Pipeline(cl::ProgramRegistry& registry, const calib::Rig& rig, const ScanOptions& options,
           fusion::TsdfVolume volume, fusion::VolumeIntegrator integrator);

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
  std::unique_ptr<NonRigidState> nonrigid_;
};

}  // namespace holocap::server
