// AtlasLayout: the per-triangle texture atlas of algorithm.md §14 (after Soucy et al. 1996 and
// Carr & Hart 2002). Triangles are paired back to back in fixed S×S texel squares: pair p holds
// triangles 2p (A) and 2p+1 (B) and sits at square (p mod n, p div n), n = ⌊width / S⌋.
//
// Inside a square, texel (i, j) (i right, j down, 0 ≤ i, j < S) belongs to A when i ≥ j, else to B.
// Each triangle's render UVs (what the GPU samples with bilinear filtering) are contracted so that
// every bilinear footprint reads only texels that triangle owns: in texel units, with texel centres
// at half-integers and an extra inset ε = 1/8 texel that absorbs Draco's texcoord quantisation,
//   A: (1.5 + 2ε, 0.5 + ε), (S − 0.5 − ε, 0.5 + ε), (S − 0.5 − ε, S − 1.5 − 2ε)   (x − y ≥ 1 + ε)
//   B: (0.5 + ε, 2.5 + 2ε), (0.5 + ε, S − 0.5 − ε), (S − 2.5 − 2ε, S − 0.5 − ε)   (y − x ≥ 2 + ε)
// for the triangle's vertices 0, 1, 2 in that order (vertex 1 at the right angle). A bilinear
// sample at (x, y) reads texels ⌊x − ½⌋ … ⌊x − ½⌋ + 1 (and likewise in y), so x − y ≥ 1 keeps A's
// reads at i − j ≥ 0 and y − x ≥ 2 keeps B's at j − i ≥ 1: the two sets are disjoint, and both
// stay inside the square. The texture therefore needs no padding or dilation between triangles;
// mip-maps would still mix squares, so writers ask for LINEAR minification (no mip-maps).
//
// UVs follow glTF: u right, v down, [0, 1] over the whole image (OBJ writers flip v).
//
// Size: width W is the smallest power of two ≥ S·⌈√pairs⌉ (or `atlas_size` when set), height the
// smallest power of two that holds ⌈pairs / n⌉ rows of squares. 100k triangles at S = 8 → 2048 ×
// 2048; 50k → 2048 × 1024. S ≥ 4 (below, B has no texel centre inside).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(atlas::AtlasLayout layout, atlas::AtlasLayout::For(mesh.num_triangles(), options));
//   std::vector<Eigen::Vector2f> uvs;
//   layout.CornerUvs(&uvs);            // 3 per triangle
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/status.h"

namespace holocap::atlas {

struct AtlasLayoutOptions {
  int square_texels = 8;      // S, the side of a pair's square
  int atlas_size = 0;         // W; 0 = the smallest power of two that fits (see above)
  int max_atlas_size = 8192;  // an automatic W never exceeds this
  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct AtlasLayout {
  static constexpr float kInset = 0.125f;  // ε, texels

  int square = 8;           // S
  int width = 0;            // W, texels
  int height = 0;           // H, texels
  int squares_per_row = 0;  // n = ⌊W / S⌋
  int64_t num_triangles = 0;

  // The layout of `num_triangles` triangles. kInvalidArgument for bad options or no triangles;
  // kResourceExhausted when they do not fit in max_atlas_size (or the fixed atlas_size), with the
  // capacity and the fixes (simplify the mesh, a smaller square_texels, a larger atlas).
  static Result<AtlasLayout> For(int64_t num_triangles, const AtlasLayoutOptions& options);

  int64_t num_pairs() const { return (num_triangles + 1) / 2; }
  int rows_used() const { return static_cast<int>((num_pairs() + squares_per_row - 1) / squares_per_row); }
  // Triangles that fit: 2n·⌊H / S⌋.
  int64_t capacity() const { return 2LL * squares_per_row * (height / square); }

  // Corner c (0, 1, 2) of triangle t in texel units (x right, y down, over the whole atlas).
  Eigen::Vector2f CornerTexel(int64_t t, int c) const;
  // The owner of texel (x, y): a triangle index, or −1 (outside every used square, or B of an
  // odd last pair).
  int64_t TexelOwner(int x, int y) const;
  // 3·num_triangles render UVs in glTF convention (CornerTexel / (W, H)).
  void CornerUvs(std::vector<Eigen::Vector2f>* uvs) const;
};

}  // namespace holocap::atlas
