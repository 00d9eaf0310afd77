// The frame's device views packed for the atlas module's kernels (atlas/kernels/atlas_view.clh):
// one AtlasView per view (world → depth / colour transforms, pinhole intrinsics, offsets), every
// view's filtered depth (metres) back to back in one buffer, and every view's undistorted colour
// as RGBA words (pack_rgba) in another. Used by AtlasBaker and PhotometricRefiner; server's
// OutputStage packs a frame once for both.
#pragma once

#include <cstddef>
#include <vector>

#include "calib/rig.h"
#include "core/cl/buffer.h"
#include "core/cl/camera_params.h"
#include "core/cl/context.h"
#include "core/cl/program_registry.h"
#include "core/mesh.h"
#include "core/status.h"
#include "fusion/device_views.h"

namespace holocap::atlas {

inline constexpr int kMaxAtlasViews = 32;  // ATLAS_MAX_VIEWS

// Host twin of AtlasView in kernels/atlas_view.clh.
struct AtlasView {
  cl_float4 color_rows[3];
  cl_float4 depth_rows[3];
  cl_float4 color_center;
  cl::CameraParams color_cam;
  cl::CameraParams depth_cam;
  cl_int color_offset;
  cl_int depth_offset;
  cl_int pad0, pad1;
};
static_assert(sizeof(AtlasView) == 224, "must match AtlasView in atlas_view.clh");
static_assert(offsetof(AtlasView, color_cam) == 112 && offsetof(AtlasView, color_offset) == 208,
              "must match AtlasView in atlas_view.clh");

class PackedAtlasViews {
 public:
  PackedAtlasViews() = default;
  // kNotFound when the registry lacks atlas::EmbeddedKernels() (pack_rgba of bake_atlas.cl).
  static Result<PackedAtlasViews> Create(cl::ProgramRegistry& registry);

  // Packs `views` (at most kMaxAtlasViews), enqueued without a host wait. `who` prefixes the
  // messages. kInvalidArgument (too many views, a sensor index outside the rig, not created),
  // kDeviceError.
  Status Pack(const fusion::DeviceViews& views, const calib::Rig& rig, const char* who);

  int num_views() const { return num_views_; }
  const cl::Buffer<cl_uchar>& views() const { return views_; }  // AtlasView[], as bytes
  const cl::Buffer<cl_float>& depth() const { return depth_; }
  const cl::Buffer<cl_uchar4>& rgba() const { return rgba_; }

 private:
  cl::Context context_;
  ::cl::Kernel pack_rgba_;
  bool created_ = false;
  int num_views_ = 0;
  cl::Buffer<cl_uchar> views_;
  cl::Buffer<cl_float> depth_;
  cl::Buffer<cl_uchar4> rgba_;
};

// The checks both kernels' launchers make on a frame's mesh: one normal per vertex and every
// triangle's indices in range (kInvalidArgument prefixed with `who`, naming what is wrong and
// `need`, what the normals are for); then positions (w = 1) and normals (w = 0) as float4s.
Status PackMeshVertices(const TriangleMesh& mesh, const char* who, const char* need, std::vector<cl_float4>* v4,
                        std::vector<cl_float4>* n4);

}  // namespace holocap::atlas
