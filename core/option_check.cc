#include "core/option_check.h"

#include <fmt/format.h>

#include <cmath>

namespace holocap {

Status CheckInRange(float value, std::string_view field, float lo, float hi) {
  if (!std::isfinite(value) || value < lo || value > hi)
    return InvalidArgumentError(fmt::format("{} = {}: must be in [{}, {}]", field, value, lo, hi));
  return OkStatus();
}

}  // namespace holocap
