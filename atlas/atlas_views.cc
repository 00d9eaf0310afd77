// PackedAtlasViews: see atlas_views.h.
#include "atlas/atlas_views.h"

#include <fmt/format.h>

#include <array>
#include <cstring>
#include <span>
#include <vector>

#include "core/cl/enqueue.h"
#include "core/cl/kernel_args.h"

namespace holocap::atlas {

Result<PackedAtlasViews> PackedAtlasViews::Create(cl::ProgramRegistry& registry) {
  PackedAtlasViews p;
  p.context_ = registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(p.pack_rgba_, registry.GetKernel("bake_atlas", "pack_rgba", {}));
  p.created_ = true;
  return p;
}

Status PackedAtlasViews::Pack(const fusion::DeviceViews& views, const calib::Rig& rig, const char* who) {
  if (!created_) return InvalidArgumentError(fmt::format("{}: PackedAtlasViews used without Create", who));
  if (views.views.size() > static_cast<size_t>(kMaxAtlasViews))
    return InvalidArgumentError(
        fmt::format("{}: {} views; at most {} are supported", who, views.views.size(), kMaxAtlasViews));
  std::vector<AtlasView> av(views.views.size());
  size_t depth_floats = 0, rgba_pixels = 0;
  for (size_t v = 0; v < views.views.size(); ++v) {
    const fusion::DeviceView& dv = views.views[v];
    if (dv.sensor_index < 0 || static_cast<size_t>(dv.sensor_index) >= rig.sensors.size())
      return InvalidArgumentError(fmt::format("{}: view {} has sensor index {}, the rig has {} sensors", who, v,
                                              dv.sensor_index, rig.sensors.size()));
    const calib::Sensor& sensor = rig.sensors[dv.sensor_index];
    AtlasView& a = av[v];
    std::memset(&a, 0, sizeof(a));
    const Transform world_T_color = dv.world_T_depth * sensor.color_T_depth.inverse();
    const std::array<cl_float4, 3> cr = fusion::TransformRows(world_T_color.inverse());
    const std::array<cl_float4, 3> dr = fusion::TransformRows(dv.world_T_depth.inverse());
    for (int r = 0; r < 3; ++r) {
      a.color_rows[r] = cr[r];
      a.depth_rows[r] = dr[r];
    }
    const Eigen::Vector3d c = world_T_color.translation();
    a.color_center = {{static_cast<float>(c.x()), static_cast<float>(c.y()), static_cast<float>(c.z()), 1.0f}};
    a.depth_cam = dv.levels[0].camera;
    a.depth_offset = static_cast<cl_int>(depth_floats);
    depth_floats += static_cast<size_t>(a.depth_cam.width) * a.depth_cam.height;
    if (dv.has_color && dv.staging.rgb.count() > 0) {
      a.color_cam = dv.staging.color_params;
      a.color_offset = static_cast<cl_int>(rgba_pixels);
      rgba_pixels += static_cast<size_t>(a.color_cam.width) * a.color_cam.height;
    } else {
      a.color_offset = -1;
    }
  }
  num_views_ = static_cast<int>(av.size());
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, depth_floats, &depth_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, rgba_pixels, &rgba_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, sizeof(AtlasView) * av.size(), &views_));
  if (num_views_ > 0)
    HOLOCAP_RETURN_IF_ERROR(views_.Write(
        context_, std::span<const cl_uchar>(reinterpret_cast<const cl_uchar*>(av.data()), sizeof(AtlasView) * av.size())));
  const ::cl::CommandQueue& q = context_.queue();
  for (size_t v = 0; v < av.size(); ++v) {
    const fusion::DeviceView& dv = views.views[v];
    const size_t dbytes = sizeof(cl_float) * static_cast<size_t>(av[v].depth_cam.width) * av[v].depth_cam.height;
    HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(
        q.enqueueCopyBuffer(dv.levels[0].depth_m.get(), depth_.get(), 0, sizeof(cl_float) * av[v].depth_offset, dbytes)));
    if (av[v].color_offset >= 0) {  // RGB bytes → RGBA words
      const cl_int pixels = av[v].color_cam.width * av[v].color_cam.height;
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(pack_rgba_, dv.staging.rgb.get(), pixels, rgba_.get(), av[v].color_offset));
      HOLOCAP_RETURN_IF_ERROR(
          HOLOCAP_CL(q.enqueueNDRangeKernel(pack_rgba_, ::cl::NullRange, ::cl::NDRange(static_cast<size_t>(pixels)))));
    }
  }
  return OkStatus();
}

Status PackMeshVertices(const TriangleMesh& mesh, const char* who, const char* need, std::vector<cl_float4>* v4,
                        std::vector<cl_float4>* n4) {
  const size_t nv = mesh.vertices.size();
  if (mesh.normals.size() != nv)
    return InvalidArgumentError(fmt::format("{}: the mesh has {} normals for {} vertices; {}", who, mesh.normals.size(),
                                            nv, need));
  for (size_t f = 0; f < mesh.triangles.size(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int k = mesh.triangles[f][c];
      if (k < 0 || static_cast<size_t>(k) >= nv)
        return InvalidArgumentError(fmt::format("{}: triangle {} has vertex index {} outside [0, {})", who, f, k, nv));
    }
  v4->resize(nv);
  n4->resize(nv);
  for (size_t i = 0; i < nv; ++i) {
    const Eigen::Vector3f& p = mesh.vertices[i];
    const Eigen::Vector3f& n = mesh.normals[i];
    (*v4)[i] = {{p.x(), p.y(), p.z(), 1.0f}};
    (*n4)[i] = {{n.x(), n.y(), n.z(), 0.0f}};
  }
  return OkStatus();
}

}  // namespace holocap::atlas
