#include "server/process/child_process.h"

#include <fmt/format.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <climits>
#include <cstdlib>
#include <cstring>

extern char** environ;

namespace holocap::server {

Result<std::string> SelfExecutable() {
  char buf[PATH_MAX];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  if (n <= 0) return InternalError(fmt::format("readlink /proc/self/exe: {}", std::strerror(errno)));
  return std::string(buf, static_cast<size_t>(n));
}

Result<pid_t> SpawnChild(const std::string& exe, const std::vector<std::string>& args,
                         const std::vector<std::string>& extra_env, int activation_fd) {
  std::vector<std::string> env_strings;
  const std::string own = std::string(kSupervisorPidEnv) + "=";
  for (char** e = environ; e && *e; ++e) {
    const std::string entry(*e);
    bool replaced = entry.rfind(own, 0) == 0;
    for (const std::string& x : extra_env)
      if (entry.substr(0, entry.find('=') + 1) == x.substr(0, x.find('=') + 1)) replaced = true;
    if (!replaced) env_strings.push_back(entry);
  }
  for (const std::string& x : extra_env) env_strings.push_back(x);
  env_strings.push_back(own + std::to_string(getpid()));
  std::vector<char*> envp, argv;
  for (std::string& s : env_strings) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::vector<std::string> argv_strings;
  argv_strings.push_back(exe);
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  for (std::string& s : argv_strings) argv.push_back(s.data());
  argv.push_back(nullptr);

  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  sigset_t empty, defaults;
  sigemptyset(&empty);
  sigemptyset(&defaults);
  for (int sig : {SIGTERM, SIGINT, SIGCHLD, SIGHUP, SIGPIPE, SIGQUIT}) sigaddset(&defaults, sig);
  posix_spawnattr_setsigmask(&attr, &empty);        // the supervisor blocks its signals for sigtimedwait
  posix_spawnattr_setsigdefault(&attr, &defaults);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  if (activation_fd >= 0) posix_spawn_file_actions_adddup2(&actions, activation_fd, kActivationFd);
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, exe.c_str(), &actions, &attr, argv.data(), envp.data());
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attr);
  if (rc != 0) return InternalError(fmt::format("posix_spawn {}: {}", exe, std::strerror(rc)));
  return pid;
}

Status WatchSupervisor() {
  const char* env = std::getenv(kSupervisorPidEnv);
  if (env == nullptr || env[0] == '\0') return OkStatus();
  const long supervisor = std::strtol(env, nullptr, 10);
  if (prctl(PR_SET_PDEATHSIG, SIGTERM) != 0)
    return InternalError(fmt::format("prctl(PR_SET_PDEATHSIG): {}", std::strerror(errno)));
  if (getppid() != supervisor)  // it died before prctl took effect
    return UnavailableError(fmt::format("the supervisor (pid {}) is gone", supervisor));
  return OkStatus();
}

bool WaitForActivation(int fd, const volatile int* stop) {
  if (fd < 0) return true;
  // Prepared: say so where ps and /proc/PID/comm show it; the name goes back on activation.
  char name[16] = {};
  prctl(PR_GET_NAME, name);
  prctl(PR_SET_NAME, kStandbyReadyName);
  struct Restore {
    const char* name;
    ~Restore() { prctl(PR_SET_NAME, name); }
  } restore{name};
  while (!*stop) {
    pollfd p{.fd = fd, .events = POLLIN, .revents = 0};
    const int r = poll(&p, 1, 100);
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) return false;
    if (r == 0) continue;
    char c = 0;
    const ssize_t n = read(fd, &c, 1);
    close(fd);
    return n == 1;
  }
  return false;
}

std::string DescribeWaitStatus(int status) {
  if (WIFEXITED(status)) return fmt::format("exit {}", WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return fmt::format("signal {} ({})", WTERMSIG(status), strsignal(WTERMSIG(status)));
  return fmt::format("status {}", status);
}

}  // namespace holocap::server
