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
// HOLOCAP_SUPERVISOR_PID set to this process. `activation_fd` >= 0 becomes the child's fd 3 (a
// standby child waits on it, see WaitForActivation). Returns the child's pid. kInternal when
// posix_spawn fails.
Result<pid_t> SpawnChild(const std::string& exe, const std::vector<std::string>& args,
                         const std::vector<std::string>& extra_env, int activation_fd = -1);

// The fd a standby child is activated through.
inline constexpr int kActivationFd = 3;

// The process name (/proc/PID/comm) of a standby that is prepared and waiting.
inline constexpr char kStandbyReadyName[] = "holocap-standby";

// A standby child (started ahead by the supervisor, already exec'd and prepared, so a restart
// skips process start-up) blocks here until the supervisor writes one byte to `fd`. True when
// activated; false when the pipe closed (the supervisor stopped or replaced the standby) or
// `*stop` became set (SIGTERM), after which the child exits 0. fd < 0: true at once.
bool WaitForActivation(int fd, const volatile int* stop);

// In a child started by SpawnChild: SIGTERM when the supervisor dies. kUnavailable when it is
// already gone. A no-op without HOLOCAP_SUPERVISOR_PID (a role started by hand).
Status WatchSupervisor();

// "exit 0", "exit 3", "signal 9 (Killed)" for a waitpid status.
std::string DescribeWaitStatus(int status);

}  // namespace holocap::server
