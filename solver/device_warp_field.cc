// DeviceWarpField. See solver/device_warp_field.h.
#include "solver/device_warp_field.h"

#include <fmt/format.h>

#include <vector>

namespace holocap::solver {

std::array<float, 12> RowMajor3x4(const Transform& t) {
  std::array<float, 12> m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) m[r * 4 + c] = static_cast<float>(t.matrix()(r, c));
  return m;
}

Result<DeviceWarpField> DeviceWarpField::Create(const cl::Context& ctx, int num_nodes) {
  if (num_nodes < 1)
    return InvalidArgumentError(fmt::format("DeviceWarpField::Create: num_nodes = {} must be ≥ 1", num_nodes));
  DeviceWarpField d;
  d.num_nodes = num_nodes;
  HOLOCAP_ASSIGN_OR_RETURN(d.rotations, cl::Buffer<cl_float>::Create(ctx, 9 * static_cast<size_t>(num_nodes)));
  HOLOCAP_ASSIGN_OR_RETURN(d.translations, cl::Buffer<cl::Float4>::Create(ctx, num_nodes));
  HOLOCAP_ASSIGN_OR_RETURN(d.global, cl::Buffer<cl_float>::Create(ctx, 12));
  return d;
}

Result<DeviceWarpField> DeviceWarpField::Upload(const cl::Context& ctx, const fusion::WarpField& warp) {
  HOLOCAP_ASSIGN_OR_RETURN(DeviceWarpField d, Create(ctx, warp.num_nodes()));
  HOLOCAP_RETURN_IF_ERROR(d.Write(ctx, warp));
  return d;
}

Status DeviceWarpField::Write(const cl::Context& ctx, const fusion::WarpField& warp) const {
  if (warp.num_nodes() != num_nodes || warp.node_translations.size() != static_cast<size_t>(num_nodes))
    return InvalidArgumentError(fmt::format(
        "DeviceWarpField::Write: the warp has {} rotations and {} translations, the device field {} nodes",
        warp.num_nodes(), warp.node_translations.size(), num_nodes));
  std::vector<cl_float> r(9 * static_cast<size_t>(num_nodes));
  std::vector<cl::Float4> t(num_nodes);
  for (int k = 0; k < num_nodes; ++k) {
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) r[9 * k + 3 * a + b] = warp.node_rotations[k](a, b);
    const Eigen::Vector3f& tk = warp.node_translations[k];
    t[k] = {tk.x(), tk.y(), tk.z(), 0.0f};
  }
  const std::array<float, 12> g = RowMajor3x4(warp.global);
  HOLOCAP_RETURN_IF_ERROR(rotations.Write(ctx, r));
  HOLOCAP_RETURN_IF_ERROR(translations.Write(ctx, t));
  return global.Write(ctx, g);
}

Result<fusion::WarpField> DeviceWarpField::Download(const cl::Context& ctx) const {
  HOLOCAP_ASSIGN_OR_RETURN(const std::vector<cl_float> r, rotations.Download(ctx));
  HOLOCAP_ASSIGN_OR_RETURN(const std::vector<cl::Float4> t, translations.Download(ctx));
  HOLOCAP_ASSIGN_OR_RETURN(const std::vector<cl_float> g, global.Download(ctx));
  fusion::WarpField warp = fusion::WarpField::Identity(num_nodes);
  for (int k = 0; k < num_nodes; ++k) {
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) warp.node_rotations[k](a, b) = r[9 * k + 3 * a + b];
    warp.node_translations[k] = Eigen::Vector3f(t[k].x, t[k].y, t[k].z);
  }
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 4; ++b) m(a, b) = g[4 * a + b];
  warp.global = Transform(m);
  return warp;
}

}  // namespace holocap::solver
