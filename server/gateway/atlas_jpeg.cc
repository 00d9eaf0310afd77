// Atlas JPEG: see atlas_jpeg.h.
#include "server/gateway/atlas_jpeg.h"

#include <fmt/format.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <vector>

namespace holocap::server {

Result<std::string> EncodeAtlasJpeg(const ColorImage& atlas, int quality) {
  if (atlas.empty()) return InvalidArgumentError("atlas JPEG: the atlas image is empty (was the atlas baked?)");
  if (quality < 1 || quality > 100)
    return InvalidArgumentError(fmt::format("atlas JPEG: quality {} is outside 1…100 (85 is usual)", quality));
  cv::Mat bgr(atlas.height(), atlas.width(), CV_8UC3);  // OpenCV wants BGR; the atlas is RGB
  for (int y = 0; y < atlas.height(); ++y) {
    uint8_t* row = bgr.ptr<uint8_t>(y);
    for (int x = 0; x < atlas.width(); ++x) {
      const Rgb8 c = atlas.at(x, y);
      row[3 * x] = c.b, row[3 * x + 1] = c.g, row[3 * x + 2] = c.r;
    }
  }
  std::vector<uint8_t> bytes;
  try {
    if (!cv::imencode(".jpg", bgr, bytes, {cv::IMWRITE_JPEG_QUALITY, quality, cv::IMWRITE_JPEG_PROGRESSIVE, 0}))
      return InternalError("atlas JPEG: cv::imencode(\".jpg\") failed (OpenCV built without JPEG?)");
  } catch (const cv::Exception& e) {
    return InternalError(fmt::format("atlas JPEG: cv::imencode: {}", e.what()));
  }
  return std::string(bytes.begin(), bytes.end());
}

Result<ColorImage> DecodeAtlasJpeg(std::string_view jpeg) {
  if (jpeg.empty()) return InvalidArgumentError("atlas JPEG: no bytes");
  cv::Mat bgr;
  try {
    const cv::Mat raw(1, static_cast<int>(jpeg.size()), CV_8UC1, const_cast<char*>(jpeg.data()));
    bgr = cv::imdecode(raw, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return InvalidArgumentError(fmt::format("atlas JPEG: cv::imdecode: {}", e.what()));
  }
  if (bgr.empty() || bgr.type() != CV_8UC3)
    return InvalidArgumentError(fmt::format("atlas JPEG: {} bytes OpenCV cannot decode as a colour image", jpeg.size()));
  ColorImage out(bgr.cols, bgr.rows);
  for (int y = 0; y < bgr.rows; ++y) {
    const uint8_t* row = bgr.ptr<uint8_t>(y);
    for (int x = 0; x < bgr.cols; ++x) out.at(x, y) = {row[3 * x + 2], row[3 * x + 1], row[3 * x]};
  }
  return out;
}

}  // namespace holocap::server
