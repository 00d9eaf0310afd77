// Range checks for options' Validate(): the error names the field, the value and the valid range.
//
// Example usage:
//   HOLOCAP_RETURN_IF_ERROR(CheckInRange(spacing_m, "detail.spacing_m", 1e-4f, 0.05f));
//   // 0.2 → "detail.spacing_m = 0.2: must be in [0.0001, 0.05]"
#pragma once

#include <string_view>

#include "core/status.h"

namespace holocap {

// kInvalidArgument when `value` is not finite or outside [lo, hi].
Status CheckInRange(float value, std::string_view field, float lo, float hi);

}  // namespace holocap
