// Binary glTF 2.0 with KHR_draco_mesh_compression, through Draco 1.5.5's glTF encoder
// (draco::GltfEncoder; Debian's libdraco is built with the transcoder).
//
// A textured mesh (TriangleMesh::textured()) gets TEXCOORD_0 from its corner UVs and one
// metallic-roughness material: baseColorTexture = the atlas as PNG (sRGB), metallic 0 and
// roughness 1 (viewers render a metallic default black), LINEAR min/mag filtering without
// mip-maps (the per-triangle atlas has no gutters between squares, atlas_layout.h), CLAMP_TO_EDGE.
// An untextured mesh gets COLOR_0 from its vertex colours when present. NORMAL when present.
// Draco puts the extension in extensionsRequired (no uncompressed fallback).
//
// Quantisation: positions 14 bits over the mesh's bounding box (0.12 mm over 2 m), normals 8
// bits, colours 8, texcoords ⌈log2(max(W, H))⌉ + 4 bits, so a UV moves less than 1/32 texel
// (inside the layout's 1/8-texel inset). Compression level 7 (offline); `compression_level` 5 for
// live (libraries.md).
//
// Example usage:
//   HOLOCAP_RETURN_IF_ERROR(atlas::WriteDracoGlb(mesh, "out/mesh/000012.glb", {}));
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/status.h"

namespace holocap::atlas {

struct GlbOptions {
  int compression_level = 7;  // Draco, 0 (fastest) … 10 (smallest)
  int position_bits = 14;
  int png_compression = 1;    // zlib level of the atlas PNG, 0 … 9 (1: fast, about 2× larger than 9)
  // kInvalidArgument naming the field.
  Status Validate() const;
};

// The GLB bytes. kInvalidArgument for an empty mesh, mismatched attribute sizes or bad options;
// kInternal when Draco refuses the mesh (its message is included).
Result<std::vector<uint8_t>> EncodeDracoGlb(const TriangleMesh& mesh, const GlbOptions& options);

// EncodeDracoGlb, then replaces `path` atomically (kDataLoss naming the path on a failed write).
Status WriteDracoGlb(const TriangleMesh& mesh, const std::string& path, const GlbOptions& options);

// The atlas as PNG bytes (OpenCV's encoder, RGB → BGR). kInternal when the encoder fails.
Result<std::vector<uint8_t>> EncodePng(const ColorImage& image, int png_compression);

}  // namespace holocap::atlas
