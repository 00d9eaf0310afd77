// The one config of `holocap supervise` / `holocap serve --config` (configs/serve/demo.yaml):
// the mesh ring, the reconstruct worker, the gateway and the supervision timings. Every error
// names the file, line and key (core/config.h) and suggests a fix; unknown keys are errors.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(SupervisorConfig config, LoadSupervisorConfig("configs/serve/demo.yaml"));
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/status.h"
#include "server/process/restart_policy.h"

namespace holocap::server {

struct SupervisorConfig {
  std::string file;  // where it was read from, for messages

  // ring: the mesh ring reconstruct → gateway.
  std::string ring_name;               // "": holocap-<supervisor pid>-meshes
  uint64_t ring_slot_bytes = 4 << 20;  // one encoded mesh (+ texture) must fit
  uint32_t ring_slots = 8;

  // reconstruct: the producer: a replay of a mesh folder or the built-in sample, or the Pipeline
  // on a recorded sequence.
  std::string meshes;      // "": the built-in sample (unless sequence is set)
  std::string sequence;    // a sequence folder: run the non-rigid Pipeline on it (excludes meshes)
  std::string pipeline_config;  // with sequence: configs/pipeline/reconstruct.yaml ("": defaults)
  // "capture": the Pipeline on the newest frame set of the capture worker's frame ring (needs
  // capture.rig; excludes meshes and sequence). "": meshes, sequence or the sample as above.
  std::string reconstruct_source;
  bool reconstruct_from_capture() const { return reconstruct_source == "capture"; }
  double fps = 0;          // 0: the manifest's (30 for the sample)
  bool loop = true;
  int position_bits = 12;
  // With sequence or source: capture: bake the atlas and stream it as a JPEG of texture_quality
  // beside UVs in the .drc (docs/stream-protocol.md "Texture"); false: vertex colour only. The
  // replay of meshes/the sample streams what the files have (vertex colour). Off unless the
  // config says so (configs/serve/*.yaml do): configs written before it keep their vertex colour,
  // and a mesh too large for the atlas (kResourceExhausted) would fail the frame.
  bool texture = false;
  int texture_quality = 85;
  // With sequence or source: capture: > 0 simplifies each streamed mesh to this many triangles
  // (the Pipeline's output.max_triangles); 0: the pipeline config's.
  int max_triangles = 0;

  // capture: the capture worker (issue #9), on when `capture_rig` is set: a CaptureSession over the
  // rig's source: maps, publishing each frame set into the frame ring and its counters into the
  // capture stats ring (docs/ipc.md), which the gateway serves on /metrics.
  std::string capture_rig;               // "": no capture process
  double capture_fps = 30;               // the rig's nominal frame rate (the synchroniser's period)
  uint64_t frame_slot_bytes = 0;         // 0: sized from the rig (every view with depth, colour, mask)
  uint32_t frame_slots = 4;
  int capture_stats_interval_ms = 500;   // the counters are published at least this often
  bool capture_enabled() const { return !capture_rig.empty(); }

  // gateway
  uint16_t port = 8080;    // 0: a free port chosen once by the supervisor (kept across restarts)
  std::string bind = "127.0.0.1";
  std::string token;       // "": $HOLOCAP_TOKEN, else a random one (printed in the viewer URL)
  std::string web;         // "": web/ of the source tree
  std::vector<std::string> allow_origins;
  int max_clients = 32;

  // supervisor
  int heartbeat_ms = 100;           // how often each child stamps its heartbeat
  int heartbeat_timeout_ms = 1000;  // a running child silent this long is hung: SIGKILL, restart
  int start_timeout_ms = 10000;     // a new child's first heartbeat must come within this
  RestartPolicyOptions restart;     // restart_backoff_ms, restart_backoff_max_ms, min_uptime_ms
  // Keep a standby instance of each child started and prepared (exec'd, meshes encoded or the
  // Pipeline warmed up), waiting on a pipe: a restart activates it instead of starting a process.
  bool standby = true;
  int stop_timeout_ms = 3000;       // SIGTERM → SIGKILL on shutdown
  std::string status_file;          // "": none; else the health JSON, rewritten atomically
  int status_interval_ms = 1000;

  Status Validate() const;
};

// kNotFound when the file is missing; kInvalidArgument "<file>:<line>:<col>: key '<k>': …".
Result<SupervisorConfig> LoadSupervisorConfig(const std::string& path);

}  // namespace holocap::server
