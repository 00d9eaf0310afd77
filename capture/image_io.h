// Image files of the sequence format (OpenCV imgcodecs): 16-bit depth PNG, 8-bit colour PNG or
// JPEG (RGB order in memory; OpenCV's BGR is converted here), 8-bit mask PNG. Every error names
// the file. Writes are atomic (temporary file beside the target, then rename).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(DepthImage depth, capture::ReadDepthPng("bar0/depth/000000.png", 0.001));
//   HOLOCAP_RETURN_IF_ERROR(capture::WriteColorImage(color, "bar0/color/000000.jpg"));
#pragma once

#include <filesystem>
#include <string_view>

#include "core/image.h"
#include "core/status.h"

namespace holocap::capture {

// Reads a 16-bit single-channel PNG as depth counts with `unit_m` metres per count.
// kNotFound: no such file. kDataLoss: truncated or undecodable. kInvalidArgument: not 16-bit or
// not one channel (the message says what was found and what is expected).
Result<DepthImage> ReadDepthPng(const std::filesystem::path& path, double unit_m);
// Writes depth.counts as a 16-bit grey PNG. kDataLoss when the write fails (disk full).
Status WriteDepthPng(const DepthImage& depth, const std::filesystem::path& path);

// Reads an 8-bit, 3-channel PNG or JPEG into RGB order. Errors as ReadDepthPng.
Result<ColorImage> ReadColorImage(const std::filesystem::path& path);
// Writes PNG or JPEG (chosen by the extension, .png/.jpg/.jpeg). `jpeg_quality` 0..100.
Status WriteColorImage(const ColorImage& color, const std::filesystem::path& path, int jpeg_quality = 95);

// Reads an 8-bit single-channel PNG mask (non-zero = foreground). Errors as ReadDepthPng.
Result<Mask> ReadMaskPng(const std::filesystem::path& path);
Status WriteMaskPng(const Mask& mask, const std::filesystem::path& path);

// Width and height of an image file, read by decoding it (used by the importers to check a file
// before copying it byte for byte). `channels` and `depth_bits` describe what was found.
struct ImageShape {
  int width = 0;
  int height = 0;
  int channels = 0;
  int depth_bits = 0;
};
Result<ImageShape> ProbeImage(const std::filesystem::path& path);


}  // namespace holocap::capture
