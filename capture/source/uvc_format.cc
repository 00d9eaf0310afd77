#include "capture/source/uvc_format.h"

#include <fmt/format.h>

#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace holocap::capture {

Result<UvcFormat> ParseUvcFormat(const std::string& text, const std::string& what) {
  if (text == "mono16") return UvcFormat::kMono16;
  if (text == "yuyv") return UvcFormat::kYuyv;
  if (text == "mjpeg") return UvcFormat::kMjpeg;
  return InvalidArgumentError(fmt::format("{}: format '{}' is not one of mono16, yuyv, mjpeg", what, text));
}

const char* UvcFormatName(UvcFormat f) {
  switch (f) {
    case UvcFormat::kMono16: return "mono16";
    case UvcFormat::kYuyv: return "yuyv";
    case UvcFormat::kMjpeg: return "mjpeg";
  }
  return "unknown";
}

size_t UvcExactFrameBytes(UvcFormat f, int width, int height) {
  return f == UvcFormat::kMjpeg ? 0 : static_cast<size_t>(width) * height * 2;
}

size_t UvcMaxFrameBytes(UvcFormat f, int width, int height) {
  return f == UvcFormat::kMjpeg ? static_cast<size_t>(width) * height * 3 : UvcExactFrameBytes(f, width, height);
}

namespace {

void CopyRgb(const cv::Mat& rgb, ColorImage* out) {
  *out = ColorImage(rgb.cols, rgb.rows);
  for (int y = 0; y < rgb.rows; ++y)
    std::memcpy(reinterpret_cast<uint8_t*>(out->data()) + static_cast<size_t>(y) * rgb.cols * 3, rgb.ptr(y),
                static_cast<size_t>(rgb.cols) * 3);
}

}  // namespace

Status DecodeUvcColor(UvcFormat format, std::span<const uint8_t> bytes, int width, int height, ColorImage* out) {
  if (format == UvcFormat::kYuyv) {
    if (bytes.size() != UvcExactFrameBytes(format, width, height) || width % 2 != 0)
      return DataLossError(fmt::format("YUYV frame: {} bytes for {}x{} (expected {}, an even width)", bytes.size(),
                                       width, height, UvcExactFrameBytes(format, width, height)));
    const cv::Mat yuyv(height, width, CV_8UC2, const_cast<uint8_t*>(bytes.data()));
    cv::Mat rgb;
    cv::cvtColor(yuyv, rgb, cv::COLOR_YUV2RGB_YUYV);
    CopyRgb(rgb, out);
    return OkStatus();
  }
  if (format == UvcFormat::kMjpeg) {
    // A JPEG cut short still decodes (libjpeg pads it with grey), so its end marker is checked
    // first; UVC devices may pad a frame with zeros after it.
    size_t end = bytes.size();
    while (end > 0 && bytes[end - 1] == 0) --end;
    if (end < 4 || bytes[0] != 0xFF || bytes[1] != 0xD8 || bytes[end - 2] != 0xFF || bytes[end - 1] != 0xD9)
      return DataLossError(fmt::format("MJPEG frame of {} bytes lacks its JPEG start (FFD8) or end (FFD9) marker",
                                       bytes.size()));
    const cv::Mat encoded(1, static_cast<int>(end), CV_8UC1, const_cast<uint8_t*>(bytes.data()));
    cv::Mat bgr = cv::imdecode(encoded, cv::IMREAD_COLOR);
    if (bgr.empty()) return DataLossError(fmt::format("MJPEG frame of {} bytes: OpenCV cannot decode it", bytes.size()));
    if (bgr.cols != width || bgr.rows != height)
      return DataLossError(fmt::format("MJPEG frame is {}x{}, expected the colour size {}x{}", bgr.cols, bgr.rows,
                                       width, height));
    cv::Mat rgb;
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    CopyRgb(rgb, out);
    return OkStatus();
  }
  return InvalidArgumentError("DecodeUvcColor: mono16 is depth, not colour");
}

}  // namespace holocap::capture
