#include "server/process/restart_policy.h"

#include <fmt/format.h>

#include <algorithm>

namespace holocap::server {

Status RestartPolicyOptions::Validate() const {
  if (backoff_ms < 0 || backoff_max_ms < backoff_ms)
    return InvalidArgumentError(fmt::format(
        "restart_backoff_ms {} / restart_backoff_max_ms {}: use 0 <= backoff <= max", backoff_ms, backoff_max_ms));
  if (min_uptime_ms < 0) return InvalidArgumentError(fmt::format("min_uptime_ms {}: must be >= 0", min_uptime_ms));
  return OkStatus();
}

std::chrono::milliseconds RestartPolicy::OnFailure(std::chrono::milliseconds healthy_for) {
  if (healthy_for.count() >= options_.min_uptime_ms) consecutive_ = 0;
  ++consecutive_;
  if (consecutive_ == 1) return std::chrono::milliseconds(0);
  int64_t delay = options_.backoff_ms;
  for (int i = 2; i < consecutive_ && delay < options_.backoff_max_ms; ++i) delay *= 2;
  return std::chrono::milliseconds(std::min<int64_t>(delay, options_.backoff_max_ms));
}

}  // namespace holocap::server
