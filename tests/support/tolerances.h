// Tolerances for comparing device results with the plain C++/Eigen references.
#pragma once

namespace holocap::testing {

// Float32 kernels against double references: relative to the magnitude of the result.
inline constexpr double kFloatRelative = 1e-6;
// Camera round trips in double.
inline constexpr double kRoundTripPx = 1e-9;
inline constexpr double kUndistortNormalised = 1e-10;

}  // namespace holocap::testing
