#include "server/process/supervisor_config.h"

#include <fmt/format.h>

#include "core/config.h"

namespace holocap::server {

Status SupervisorConfig::Validate() const {
  const std::string where = file.empty() ? "serve config" : file;
  if (ring_slots < 2) return InvalidArgumentError(fmt::format("{}: ring.slots {}: at least 2", where, ring_slots));
  if (!(fps >= 0 && fps <= 1000)) return InvalidArgumentError(fmt::format("{}: reconstruct.fps {}: use 0 (the manifest's) to 1000", where, fps));
  if (heartbeat_ms < 1 || heartbeat_timeout_ms < 2 * heartbeat_ms)
    return InvalidArgumentError(fmt::format(
        "{}: supervisor.heartbeat_timeout_ms {} must be at least twice heartbeat_ms {} (a late heartbeat is not a hang)",
        where, heartbeat_timeout_ms, heartbeat_ms));
  if (start_timeout_ms < heartbeat_timeout_ms)
    return InvalidArgumentError(fmt::format("{}: supervisor.start_timeout_ms {}: at least heartbeat_timeout_ms {}",
                                            where, start_timeout_ms, heartbeat_timeout_ms));
  if (stop_timeout_ms < 0 || status_interval_ms < 10)
    return InvalidArgumentError(fmt::format("{}: supervisor.stop_timeout_ms >= 0 and status_interval_ms >= 10", where));
  if (Status s = restart.Validate(); !s.ok()) return s.WithContext(where + ": supervisor");
  return OkStatus();
}

namespace {

template <class T>
Status Read(const ConfigNode& node, const char* key, T* out) {
  HOLOCAP_ASSIGN_OR_RETURN(*out, node.GetOr<T>(key, *out));
  return OkStatus();
}

Status ReadInt(const ConfigNode& node, const char* key, int lo, int hi, int* out, const char* hint) {
  HOLOCAP_ASSIGN_OR_RETURN(const int v, node.GetOr<int>(key, *out));
  if (v < lo || v > hi) {
    HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode child, node.Child(key));
    return child.Error(fmt::format("{} is outside {}…{} ({})", v, lo, hi, hint));
  }
  *out = v;
  return OkStatus();
}

Result<ConfigNode> Section(const ConfigNode& root, const char* key, std::vector<std::string_view> keys) {
  if (!root.Has(key)) return ConfigNode();
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, root.Child(key));
  if (!n.IsMap()) return n.Error("expected a map of settings (see configs/serve/demo.yaml)");
  HOLOCAP_RETURN_IF_ERROR(n.CheckKnownKeys(keys));
  return n;
}

}  // namespace

Result<SupervisorConfig> LoadSupervisorConfig(const std::string& path) {
  HOLOCAP_ASSIGN_OR_RETURN(const Config config, Config::Load(path));
  const ConfigNode root = config.root();
  SupervisorConfig c;
  c.file = path;
  HOLOCAP_RETURN_IF_ERROR(
      root.CheckKnownKeys({"format", "version", "ring", "reconstruct", "capture", "gateway", "supervisor"}));
  HOLOCAP_ASSIGN_OR_RETURN(const std::string format, root.GetOr<std::string>("format", "holocap-serve"));
  if (format != "holocap-serve") {
    HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode f, root.Child("format"));
    return f.Error(fmt::format("'{}' is not a serve config; expected 'holocap-serve' (configs/serve/demo.yaml)", format));
  }
  HOLOCAP_ASSIGN_OR_RETURN(const int version, root.GetOr<int>("version", 1));
  if (version != 1) {
    HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode v, root.Child("version"));
    return v.Error(fmt::format("version {} is not supported; this build reads version 1", version));
  }

  HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode ring, Section(root, "ring", {"name", "slot_bytes", "slots"}));
  if (ring.IsMap()) {
    HOLOCAP_RETURN_IF_ERROR(Read(ring, "name", &c.ring_name));
    HOLOCAP_RETURN_IF_ERROR(Read(ring, "slot_bytes", &c.ring_slot_bytes));
    int slots = static_cast<int>(c.ring_slots);
    HOLOCAP_RETURN_IF_ERROR(ReadInt(ring, "slots", 2, 4096, &slots, "use 2 to 4096 slots; 8 holds ~0.25 s at 30 fps"));
    c.ring_slots = static_cast<uint32_t>(slots);
    if (c.ring_slot_bytes < 1024 || c.ring_slot_bytes > (1ull << 30)) {
      HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode n, ring.Child("slot_bytes"));
      return n.Error(fmt::format("{} is outside 1 KiB…1 GiB (one encoded mesh plus its texture must fit; 4194304 "
                                 "is plenty for 50k triangles)",
                                 c.ring_slot_bytes));
    }
  }
  HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode rec,
                           Section(root, "reconstruct", {"meshes", "sequence", "source", "pipeline_config", "fps",
                                                         "loop", "position_bits", "texture", "texture_quality",
                                                         "max_triangles"}));
  if (rec.IsMap()) {
    HOLOCAP_RETURN_IF_ERROR(Read(rec, "meshes", &c.meshes));
    HOLOCAP_RETURN_IF_ERROR(Read(rec, "sequence", &c.sequence));
    HOLOCAP_RETURN_IF_ERROR(Read(rec, "pipeline_config", &c.pipeline_config));
    if (!c.meshes.empty() && !c.sequence.empty()) {
      HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode n, rec.Child("sequence"));
      return n.Error("set either reconstruct.meshes (replay) or reconstruct.sequence (the Pipeline), not both");
    }
    HOLOCAP_RETURN_IF_ERROR(Read(rec, "source", &c.reconstruct_source));
    if (!c.reconstruct_source.empty()) {
      HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode n, rec.Child("source"));
      if (c.reconstruct_source != "capture")
        return n.Error(fmt::format("'{}' is not a source; use capture (the capture worker's frame ring), or leave it "
                                   "out for meshes, sequence or the sample",
                                   c.reconstruct_source));
      if (!c.meshes.empty() || !c.sequence.empty())
        return n.Error("source: capture reconstructs live frames; remove reconstruct.meshes and reconstruct.sequence");
    }
    HOLOCAP_RETURN_IF_ERROR(Read(rec, "fps", &c.fps));
    if (!(c.fps >= 0 && c.fps <= 1000)) {
      HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode n, rec.Child("fps"));
      return n.Error(fmt::format("{} is outside 0…1000 (0: the manifest's fps)", c.fps));
    }
    HOLOCAP_RETURN_IF_ERROR(Read(rec, "loop", &c.loop));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(rec, "position_bits", 8, 20, &c.position_bits, "Draco quantisation; 12 is usual"));
    HOLOCAP_RETURN_IF_ERROR(Read(rec, "texture", &c.texture));
    HOLOCAP_RETURN_IF_ERROR(
        ReadInt(rec, "texture_quality", 1, 100, &c.texture_quality, "the atlas JPEG quality; 85 is usual"));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(rec, "max_triangles", 0, 100000000, &c.max_triangles,
                                    "0 keeps the pipeline config's budget; 50000 suits a live stream"));
  }
  HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode cap, Section(root, "capture", {"rig", "fps", "frame_slot_bytes",
                                                                            "frame_slots", "stats_interval_ms"}));
  if (cap.IsMap()) {
    HOLOCAP_RETURN_IF_ERROR(Read(cap, "rig", &c.capture_rig));
    HOLOCAP_RETURN_IF_ERROR(Read(cap, "fps", &c.capture_fps));
    if (!(c.capture_fps >= 0.1 && c.capture_fps <= 1000)) {
      HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode n, cap.Child("fps"));
      return n.Error(fmt::format("{} is outside 0.1…1000 (the rig's nominal frame rate, e.g. 30)", c.capture_fps));
    }
    HOLOCAP_RETURN_IF_ERROR(Read(cap, "frame_slot_bytes", &c.frame_slot_bytes));
    if (c.frame_slot_bytes != 0 && (c.frame_slot_bytes < 1024 || c.frame_slot_bytes > (4ull << 30))) {
      HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode n, cap.Child("frame_slot_bytes"));
      return n.Error(fmt::format("{} is outside 1 KiB…4 GiB (0 sizes the slot from the rig: every view's depth, "
                                 "colour and mask)",
                                 c.frame_slot_bytes));
    }
    int slots = static_cast<int>(c.frame_slots);
    HOLOCAP_RETURN_IF_ERROR(ReadInt(cap, "frame_slots", 2, 4096, &slots,
                                    "use 2 to 4096 slots; 4 hold ~0.13 s at 30 fps"));
    c.frame_slots = static_cast<uint32_t>(slots);
    HOLOCAP_RETURN_IF_ERROR(ReadInt(cap, "stats_interval_ms", 10, 60'000, &c.capture_stats_interval_ms,
                                    "500 is usual; /metrics is at most this stale"));
  }
  HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode gw, Section(root, "gateway", {"port", "bind", "token", "web",
                                                                          "allow_origins", "max_clients"}));
  if (gw.IsMap()) {
    int port = c.port;
    HOLOCAP_RETURN_IF_ERROR(ReadInt(gw, "port", 0, 65535, &port, "0 picks a free port"));
    c.port = static_cast<uint16_t>(port);
    HOLOCAP_RETURN_IF_ERROR(Read(gw, "bind", &c.bind));
    HOLOCAP_RETURN_IF_ERROR(Read(gw, "token", &c.token));
    HOLOCAP_RETURN_IF_ERROR(Read(gw, "web", &c.web));
    HOLOCAP_RETURN_IF_ERROR(Read(gw, "allow_origins", &c.allow_origins));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(gw, "max_clients", 1, 4096, &c.max_clients, "WebSocket clients at once"));
  }
  HOLOCAP_ASSIGN_OR_RETURN(
      const ConfigNode sup,
      Section(root, "supervisor", {"heartbeat_ms", "heartbeat_timeout_ms", "start_timeout_ms", "restart_backoff_ms",
                                   "restart_backoff_max_ms", "min_uptime_ms", "standby", "stop_timeout_ms", "status_file",
                                   "status_interval_ms"}));
  if (sup.IsMap()) {
    constexpr int kHour = 3'600'000;
    HOLOCAP_RETURN_IF_ERROR(ReadInt(sup, "heartbeat_ms", 1, 60'000, &c.heartbeat_ms, "100 is usual"));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(sup, "heartbeat_timeout_ms", 2, kHour, &c.heartbeat_timeout_ms,
                                    "at least twice heartbeat_ms"));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(sup, "start_timeout_ms", 2, kHour, &c.start_timeout_ms,
                                    "loading and encoding the meshes must fit"));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(sup, "restart_backoff_ms", 0, kHour, &c.restart.backoff_ms, "100 is usual"));
    HOLOCAP_RETURN_IF_ERROR(
        ReadInt(sup, "restart_backoff_max_ms", 0, kHour, &c.restart.backoff_max_ms, "5000 is usual"));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(sup, "min_uptime_ms", 0, kHour, &c.restart.min_uptime_ms, "1000 is usual"));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(sup, "stop_timeout_ms", 0, kHour, &c.stop_timeout_ms, "3000 is usual"));
    HOLOCAP_RETURN_IF_ERROR(Read(sup, "standby", &c.standby));
    HOLOCAP_RETURN_IF_ERROR(Read(sup, "status_file", &c.status_file));
    HOLOCAP_RETURN_IF_ERROR(ReadInt(sup, "status_interval_ms", 10, kHour, &c.status_interval_ms, "1000 is usual"));
  }
  if (c.reconstruct_from_capture() && !c.capture_enabled()) {
    HOLOCAP_ASSIGN_OR_RETURN(const ConfigNode n, rec.Child("source"));
    return n.Error("source: capture needs a capture: section with a rig (configs/serve/capture.yaml)");
  }
  HOLOCAP_RETURN_IF_ERROR(c.Validate());
  return c;
}

}  // namespace holocap::server
