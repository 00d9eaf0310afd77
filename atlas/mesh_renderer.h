// RenderMeshColor: what a viewer shows of an output mesh from a pinhole camera, for scoring
// texture quality against a held-out ground-truth view (holocap eval --color, docs/formats.md).
//
// The mesh is z-buffered with the simulator's rasteriser (capture/simulator/rasterizer.h, no
// back-face culling, perspective-correct barycentrics); each covered pixel gets
//   kTexture: the texture at the interpolated corner UV, bilinear with clamp-to-edge (texel
//             centres at half-integers, as OpenGL/WebGL LINEAR sampling);
//   kVertexColor: the barycentric blend of the vertex colours (grey 128 without colours).
// Unshaded: the output's colour already holds the studio's lighting, as the captured images do.
//
// Example usage:
//   ColorImage image;
//   Mask covered;
//   HOLOCAP_RETURN_IF_ERROR(atlas::RenderMeshColor(mesh, camera, world_T_camera, atlas::MeshColorSource::kTexture,
//                                                  &image, &covered));
#pragma once

#include "core/camera_model.h"
#include "core/image.h"
#include "core/mesh.h"
#include "core/se3.h"
#include "core/status.h"

namespace holocap::atlas {

enum class MeshColorSource { kTexture, kVertexColor };

// `camera` must be distortion-free. kInvalidArgument for an empty mesh, kTexture on an untextured
// mesh, a distorted camera.
Status RenderMeshColor(const TriangleMesh& mesh, const CameraModel& camera, const Transform& world_T_camera,
                       MeshColorSource source, ColorImage* color, Mask* covered);

// Supersampling: a camera pixel integrates the light over its area, and the simulator's
// ground truth filters its texture over each pixel's footprint (capture/simulator/subject.h). An
// output mesh whose triangles or texels are smaller than a pixel, point-sampled once per pixel,
// aliases instead. With `supersample` = s (odd), the mesh is rasterised on an s×s finer grid and
// each pixel gets the mean colour of its sub-samples that hit the mesh; coverage stays the pixel
// centre's (the centre sub-sample), as for s = 1, so silhouettes are not blended with background
// (neither are the ground truth's).
struct RenderOptions {
  int supersample = 1;
};
// kInvalidArgument also for an even supersample or one outside 1..15.
Status RenderMeshColor(const TriangleMesh& mesh, const CameraModel& camera, const Transform& world_T_camera,
                       MeshColorSource source, const RenderOptions& options, ColorImage* color, Mask* covered);
// Both sources from one rasterisation (each image null to skip it, not both; `texture_color`
// needs a textured mesh): the same images as two RenderMeshColor calls, at the cost of one.
Status RenderMeshColors(const TriangleMesh& mesh, const CameraModel& camera, const Transform& world_T_camera,
                        const RenderOptions& options, ColorImage* vertex_color, ColorImage* texture_color,
                        Mask* covered);

// Peak signal-to-noise ratio (dB, peak 255) over the pixels where `where` is non-zero, all three
// channels; also returns how many pixels that was. +inf for identical images.
struct PsnrResult {
  double psnr_db = 0;
  double mse = 0;
  int64_t pixels = 0;
};
Result<PsnrResult> MaskedPsnr(const ColorImage& a, const ColorImage& b, const Mask& where);

}  // namespace holocap::atlas
