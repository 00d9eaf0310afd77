// When the supervisor restarts a failed child (style.md §4, reliability.md G10): at once after a
// child that had been healthy (heartbeating) for at least min_uptime, otherwise with a doubling
// backoff, so a child that crashes at start-up does not spin.
//
// Example usage:
//   RestartPolicy policy({.backoff_ms = 100, .backoff_max_ms = 5000, .min_uptime_ms = 1000});
//   const std::chrono::milliseconds delay = policy.OnFailure(healthy_for);
#pragma once

#include <chrono>

#include "core/status.h"

namespace holocap::server {

struct RestartPolicyOptions {
  int backoff_ms = 100;       // the delay after the second quick failure in a row
  int backoff_max_ms = 5000;  // the cap of the doubling
  int min_uptime_ms = 1000;   // healthy this long: the next failure restarts at once

  Status Validate() const;
};

class RestartPolicy {
 public:
  explicit RestartPolicy(const RestartPolicyOptions& options = {}) : options_(options) {}

  // A failure of a child that had been healthy for `healthy_for` (0 if it never sent a
  // heartbeat). Returns the delay before the restart: 0 for the first failure after a healthy
  // run of >= min_uptime, then backoff_ms, 2 x backoff_ms, … up to backoff_max_ms.
  std::chrono::milliseconds OnFailure(std::chrono::milliseconds healthy_for);
  // Quick failures in a row, this one included.
  int consecutive_failures() const { return consecutive_; }

 private:
  RestartPolicyOptions options_;
  int consecutive_ = 0;
};

}  // namespace holocap::server
