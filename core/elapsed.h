// Wall-clock milliseconds since a steady-clock time point, for stage timings in reports.
#pragma once

#include <chrono>

namespace holocap {

inline double MillisecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace holocap
