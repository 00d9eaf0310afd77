// The supervisor process (style.md §4): creates the mesh ring, starts the reconstruct worker and
// the gateway as children (posix_spawn of this holocap binary), and watches them — child exit
// through waitpid (SIGCHLD), hangs through the ring heartbeats — restarting a crashed child (any
// signal, exit != 0) or a hung one (SIGKILL after heartbeat_timeout_ms) per RestartPolicy. It
// reports health in its log and, when configured, as a JSON status file (docs/ipc.md), and talks
// to systemd (Type=notify): READY=1 once every child has sent a heartbeat, WATCHDOG=1 every
// half WATCHDOG_USEC, STOPPING=1. SIGTERM/SIGINT stop the children (SIGTERM, then SIGKILL after
// stop_timeout_ms), remove the ring and return OK.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(SupervisorConfig config, LoadSupervisorConfig(path));
//   HOLOCAP_RETURN_IF_ERROR(RunSupervisor(config, "info"));
#pragma once

#include <string>

#include "core/status.h"
#include "server/process/supervisor_config.h"

namespace holocap::server {

// Runs until SIGTERM or SIGINT. kUnavailable when the ring cannot be created; kInvalidArgument for
// a bad config. `log_level` is passed on to the children (--log-level).
Status RunSupervisor(const SupervisorConfig& config, const std::string& log_level);

}  // namespace holocap::server
