// The atlas image of a textured live mesh as the stream carries it: a baseline JPEG (OpenCV
// imgcodecs, 4:2:0), sRGB, rows top to bottom, so v = 0 is the first row (the glTF UV convention
// of TriangleMesh::corner_uvs; docs/stream-protocol.md "Texture").
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::string jpeg, EncodeAtlasJpeg(mesh.texture, 85));
//   HOLOCAP_ASSIGN_OR_RETURN(ColorImage back, DecodeAtlasJpeg(jpeg));
#pragma once

#include <string>
#include <string_view>

#include "core/image.h"
#include "core/status.h"

namespace holocap::server {

// kInvalidArgument for an empty image or a quality outside 1…100; kInternal when OpenCV fails.
Result<std::string> EncodeAtlasJpeg(const ColorImage& atlas, int quality);

// kInvalidArgument for bytes OpenCV cannot decode as a colour image.
Result<ColorImage> DecodeAtlasJpeg(std::string_view jpeg);

}  // namespace holocap::server
