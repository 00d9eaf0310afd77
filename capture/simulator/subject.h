// An animated subject for the studio simulator: a triangle mesh whose vertex positions change
// with time while its topology, vertex count and vertex order stay fixed, so vertex i is the same
// material point in every frame (ground-truth correspondences), plus its appearance.
//
// World frame of the sequence format: metres, +Y up, the floor at y = 0, the stage centre at
// x = z = 0. Every subject is placed by FitToStage() from its rest shape (t = 0): uniformly scaled
// so that its largest bounding-box side is `size_m` (1.75 m, human size), standing on the floor
// (min y = 0) and centred at x = z = 0. The same similarity applies at every time, so the motion
// stays physical (speeds scale with the size).
//
// Subject specs (`holocap simulate --subject`, capture/simulator/README.md):
//   cesiumman                 the shipped CesiumMan walk (configs/subjects/cesiumman)
//   gltf:PATH[:ANIMATION]     a glTF 2.0 / GLB asset; ANIMATION is a name or an index (default 0)
//   mesh:PATH:MOTION          a static PLY or OBJ driven by MOTION (mesh_subject.h)
//   md2:PATH                  a vertex-animated Quake II MD2 model
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/image.h"
#include "core/mesh.h"
#include "core/status.h"

namespace holocap::capture {

class Subject {
 public:
  virtual ~Subject() = default;

  const std::string& name() const { return name_; }
  // The period of the motion in seconds; times wrap modulo it. 0 for a static subject.
  virtual double duration_s() const = 0;
  // World positions (metres) of the #V vertices at time `t_s`; `positions` is resized to #V.
  void PositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const;

  size_t num_vertices() const { return num_vertices_; }
  // #F vertex triples, counter-clockwise seen from outside. Fixed over time.
  const std::vector<Eigen::Vector3i>& triangles() const { return triangles_; }
  // #V sRGB base colours (texture colour at the vertex for textured subjects).
  const std::vector<Rgb8>& vertex_colors() const { return vertex_colors_; }
  // #V texture coordinates (u right, v down, [0, 1] over the image) or empty.
  const std::vector<Eigen::Vector2f>& uvs() const { return uvs_; }
  // #F flags: 1 when the triangle takes its colour from texture(), else from vertex_colors().
  const std::vector<uint8_t>& triangle_textured() const { return triangle_textured_; }
  const ColorImage& texture() const { return texture_; }  // empty when untextured

  // Ground truth at `t_s`: positions, triangles, per-vertex normals and colours.
  TriangleMesh MeshAt(double t_s) const;

  // Bilinear texture lookup with wrap-around (glTF's default REPEAT), as float RGB 0..255.
  Eigen::Vector3f SampleTexture(const Eigen::Vector2f& uv) const;
  // The same, filtered over a pixel's footprint of `texels_per_pixel` level-0 texels (trilinear
  // over a 2×2 box mip pyramid, as a GPU samples textures): what a camera pixel that integrates
  // the light over its area sees of a texture it minifies. At ≤ 1 texel per pixel this is the
  // plain bilinear lookup.
  Eigen::Vector3f SampleTexture(const Eigen::Vector2f& uv, float texels_per_pixel) const;
  // The same over the pixel's true, anisotropic footprint: `dx_texels` and `dy_texels` are how far
  // the texture position moves (in level-0 texels) one pixel right and one pixel down. Up to
  // kMaxAnisotropy trilinear probes spaced along the longer axis, each filtered over the shorter
  // one (as GPUs' anisotropic filtering): at grazing incidence the isotropic lookup above blurs the
  // texture over the long axis in both directions, which the camera pixel does not.
  static constexpr int kMaxAnisotropy = 16;
  Eigen::Vector3f SampleTexture(const Eigen::Vector2f& uv, const Eigen::Vector2f& dx_texels,
                                const Eigen::Vector2f& dy_texels) const;

 protected:
  // Positions before placement on the stage (the asset's own frame and units).
  virtual void RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const = 0;
  // Computes the placement from the raw rest shape at t = 0 (see the file comment), makes the
  // triangles counter-clockwise from outside (flips them all when the signed volume is negative)
  // and fills vertex colours from the texture where uvs exist. Call at the end of loading.
  // kInvalidArgument when the mesh is empty, an index is out of range or the shape is degenerate.
  Status FinishLoading(double size_m = 1.75);

  std::string name_;
  size_t num_vertices_ = 0;
  std::vector<Eigen::Vector3i> triangles_;
  std::vector<Rgb8> vertex_colors_;
  std::vector<Eigen::Vector2f> uvs_;
  std::vector<uint8_t> triangle_textured_;
  ColorImage texture_;
  std::vector<ColorImage> mips_;  // texture_ halved 1, 2, ... times down to 1×1 (FinishLoading)
  // When false, FinishLoading() leaves the raw positions where they are (the subclass already
  // placed them on the stage in metres).
  bool fit_to_stage_ = true;
  float scale_ = 1.0f;
  Eigen::Vector3f offset_ = Eigen::Vector3f::Zero();  // world = scale * raw + offset
};

// Builds a subject from a spec string (above). Relative paths resolve against the current
// directory, then against `source_dir` (the source tree, where configs/ lives).
// kInvalidArgument for a malformed spec, naming it and listing the valid forms; kNotFound for a
// missing asset; loader errors name the file.
Result<std::unique_ptr<Subject>> MakeSubject(const std::string& spec, const std::filesystem::path& source_dir);

// Per-vertex area-weighted unit normals of a mesh.
void ComputeVertexNormals(std::span<const Eigen::Vector3f> vertices, std::span<const Eigen::Vector3i> triangles,
                          std::vector<Eigen::Vector3f>* normals);

}  // namespace holocap::capture
