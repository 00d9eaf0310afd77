// StageTimer: per-stage wall times of one frame for the Pipeline's reports (server/pipeline.h).
#pragma once

#include <chrono>
#include <map>
#include <string>

#include "core/cl/context.h"
#include "core/status.h"

namespace holocap::server {

class StageTimer {
 public:
  StageTimer(const cl::Context& ctx, std::map<std::string, double>* out) : ctx_(ctx), out_(out) {}
  // Waits for the queue (stage timing needs it; this is between stages, never inside a solver
  // iteration) and adds the time since the previous mark to `stage`.
  Status Mark(const std::string& stage) {
    HOLOCAP_RETURN_IF_ERROR(ctx_.Finish());
    const auto now = std::chrono::steady_clock::now();
    (*out_)[stage] += std::chrono::duration<double, std::milli>(now - last_).count();
    last_ = now;
    return OkStatus();
  }

 private:
  const cl::Context& ctx_;
  std::map<std::string, double>* out_;
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

}  // namespace holocap::server
