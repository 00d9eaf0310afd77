#include "fusion/device_views.h"

#include <fmt/format.h>

#include <cmath>

namespace holocap::fusion {
namespace {

Status Positive(float value, const char* field) {
  if (!std::isfinite(value) || !(value > 0.0f))
    return InvalidArgumentError(
        fmt::format("BuildViewsOptions.{} = {}: must be a finite positive number", field, value));
  return Status();
}

}  // namespace

Status BuildViewsOptions::Validate() const {
  HOLOCAP_RETURN_IF_ERROR(Positive(bilateral_sigma_range_m, "bilateral_sigma_range_m"));
  HOLOCAP_RETURN_IF_ERROR(Positive(bilateral_sigma_space_px, "bilateral_sigma_space_px"));
  HOLOCAP_RETURN_IF_ERROR(Positive(bilateral_max_delta_m, "bilateral_max_delta_m"));
  HOLOCAP_RETURN_IF_ERROR(Positive(normal_central_max_delta_m, "normal_central_max_delta_m"));
  HOLOCAP_RETURN_IF_ERROR(Positive(normal_one_sided_max_delta_m, "normal_one_sided_max_delta_m"));
  HOLOCAP_RETURN_IF_ERROR(Positive(pyramid_max_delta_m, "pyramid_max_delta_m"));
  if (bilateral_radius_px < 0 || bilateral_radius_px > 7)
    return InvalidArgumentError(fmt::format(
        "BuildViewsOptions.bilateral_radius_px = {}: must be in [0, 7] (2 gives the 5x5 window)",
        bilateral_radius_px));
  return Status();
}

std::array<cl_float4, 3> TransformRows(const Transform& t) {
  std::array<cl_float4, 3> rows;
  const Eigen::Matrix<double, 3, 4> m = t.matrix().topRows<3>();
  for (int r = 0; r < 3; ++r)
    rows[r] = {{static_cast<float>(m(r, 0)), static_cast<float>(m(r, 1)), static_cast<float>(m(r, 2)),
                static_cast<float>(m(r, 3))}};
  return rows;
}

}  // namespace holocap::fusion
