// Starting and watching the supervisor's children: SpawnChild runs /proc/self/exe (this very
// holocap binary) with a role subcommand through posix_spawn, with the signal mask and
// dispositions reset; WatchSupervisor, called first by each role, makes the child exit when the
// supervisor that started it dies (PR_SET_PDEATHSIG), so no orphan keeps a port or a ring.
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

#include "core/status.h"

namespace holocap::server {

// The environment variable a supervisor sets to its pid for its children.
inline constexpr char kSupervisorPidEnv[] = "HOLOCAP_SUPERVISOR_PID";

// The path of the running executable (readlink /proc/self/exe).
Result<std::string> SelfExecutable();

// Starts `exe args...` with the current environment plus `extra_env` ("NAME=value"), and
// HOLOCAP_SUPERVISOR_PID set to this process. Returns the child's pid. kInternal when posix_spawn fails.
Result<pid_t> SpawnChild(const std::string& exe, const std::vector<std::string>& args,
                         const std::vector<std::string>& extra_env);

// In a child started by SpawnChild: SIGTERM when the supervisor dies. kUnavailable when it is
// already gone. A no-op without HOLOCAP_SUPERVISOR_PID (a role started by hand).
Status WatchSupervisor();

// "exit 0", "exit 3", "signal 9 (Killed)" for a waitpid status.
std::string DescribeWaitStatus(int status);

}  // namespace holocap::server
