// Pixel formats of UVC streams (UVC 1.5 payload formats) and their conversion to holocap's
// images: Mono16 depth (little-endian counts), YUYV 4:2:2 colour (uncompressed, UVC 1.5
// "Uncompressed Payload"; Y0 U Y1 V per pixel pair) and MJPEG colour (one JPEG per frame). Colour
// comes out as RGB8, like the other sources' colour: YUYV through OpenCV's cv::cvtColor
// (COLOR_YUV2RGB_YUYV: BT.601, Y in 16..235), MJPEG through cv::imdecode.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "core/image.h"
#include "core/status.h"

namespace holocap::capture {

enum class UvcFormat { kMono16, kYuyv, kMjpeg };

// "mono16", "yuyv", "mjpeg"; kInvalidArgument naming `what` otherwise.
Result<UvcFormat> ParseUvcFormat(const std::string& text, const std::string& what);
const char* UvcFormatName(UvcFormat f);

// Bytes a whole frame must have: width·height·2 for Mono16 and YUYV, 0 (variable) for MJPEG.
size_t UvcExactFrameBytes(UvcFormat f, int width, int height);
// The most a frame may have: the exact size, or width·height·3 for MJPEG (a JPEG of a
// natural image at any usual quality is far smaller).
size_t UvcMaxFrameBytes(UvcFormat f, int width, int height);

// A YUYV or MJPEG frame to RGB8 at width x height. kDataLoss for a frame of the wrong size, a
// JPEG without its start (FFD8) or end (FFD9) marker, one OpenCV cannot decode, or one of
// another size.
Status DecodeUvcColor(UvcFormat format, std::span<const uint8_t> bytes, int width, int height, ColorImage* out);

}  // namespace holocap::capture
