#include "capture/image_io.h"

#include "core/file_io.h"

#include <fmt/format.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

namespace holocap::capture {
namespace {

namespace fs = std::filesystem;

Result<std::vector<uchar>> ReadBytes(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return NotFoundError(fmt::format("{}: no such file", path.string()));
  if (!fs::is_regular_file(path, ec)) return InvalidArgumentError(fmt::format("{}: not a regular file", path.string()));
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(fmt::format("{}: cannot open the file (check permissions)", path.string()));
  std::vector<uchar> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) return DataLossError(fmt::format("{}: read error", path.string()));
  return bytes;
}

bool HasPrefix(const std::vector<uchar>& b, const uchar* magic, size_t n) {
  return b.size() >= n && std::memcmp(b.data(), magic, n) == 0;
}

// OpenCV (libpng, libjpeg) can hand back a partly decoded image for a file cut short, with only a
// warning on stderr. So the end markers are checked by hand first: a PNG must end with its IEND
// chunk, a JPEG with the EOI marker (FF D9, allowing a little trailing padding).
Status CheckComplete(const fs::path& path, const std::vector<uchar>& b) {
  static const uchar kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  static const uchar kIend[8] = {'I', 'E', 'N', 'D', 0xae, 0x42, 0x60, 0x82};
  if (b.empty()) return DataLossError(fmt::format("{}: the file is empty", path.string()));
  if (HasPrefix(b, kPng, 8)) {
    if (b.size() < 8 + 12 || std::memcmp(b.data() + b.size() - 8, kIend, 8) != 0)
      return DataLossError(fmt::format("{}: truncated PNG (no IEND chunk at the end; the file was cut short)",
                                       path.string()));
    return OkStatus();
  }
  if (b.size() >= 2 && b[0] == 0xff && b[1] == 0xd8) {
    const size_t from = b.size() > 64 ? b.size() - 64 : 2;
    for (size_t i = b.size() - 1; i > from; --i)
      if (b[i - 1] == 0xff && b[i] == 0xd9) return OkStatus();
    return DataLossError(fmt::format("{}: truncated JPEG (no end-of-image marker; the file was cut short)",
                                     path.string()));
  }
  return OkStatus();  // other formats: leave it to the decoder
}

std::string Describe(const cv::Mat& m) {
  const int bits = m.depth() == CV_8U ? 8 : m.depth() == CV_16U ? 16 : m.depth() == CV_32F ? 32 : -1;
  return fmt::format("{}-bit {}-channel", bits, m.channels());
}

Result<cv::Mat> Decode(const fs::path& path) {
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<uchar> bytes, ReadBytes(path));
  HOLOCAP_RETURN_IF_ERROR(CheckComplete(path, bytes));
  cv::Mat m;
  try {
    m = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    return DataLossError(fmt::format("{}: cannot decode the image: {}", path.string(), e.what()));
  }
  if (m.empty()) return DataLossError(fmt::format("{}: cannot decode the image (corrupt or not a PNG/JPEG)", path.string()));
  return m;
}

Status Encode(const cv::Mat& m, const fs::path& path, const std::vector<int>& params) {
  std::string ext = path.extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext != ".png" && ext != ".jpg" && ext != ".jpeg")
    return InvalidArgumentError(fmt::format("{}: unsupported image extension '{}' (use .png or .jpg)", path.string(), ext));
  std::vector<uchar> buf;
  try {
    if (!cv::imencode(ext, m, buf, params))
      return InternalError(fmt::format("{}: OpenCV could not encode the image", path.string()));
  } catch (const cv::Exception& e) {
    return InternalError(fmt::format("{}: OpenCV could not encode the image: {}", path.string(), e.what()));
  }
  return WriteFileAtomically(path.string(), std::string_view(reinterpret_cast<const char*>(buf.data()), buf.size()));
}

}  // namespace


Result<DepthImage> ReadDepthPng(const fs::path& path, double unit_m) {
  HOLOCAP_ASSIGN_OR_RETURN(cv::Mat m, Decode(path));
  if (m.type() != CV_16UC1)
    return InvalidArgumentError(fmt::format(
        "{}: expected a 16-bit single-channel depth PNG, got a {} image (depth must be written as uint16 counts)",
        path.string(), Describe(m)));
  DepthImage depth;
  depth.unit_m = unit_m;
  depth.counts = Image<uint16_t>(m.cols, m.rows);
  for (int y = 0; y < m.rows; ++y) std::memcpy(&depth.counts.at(0, y), m.ptr<uint16_t>(y), m.cols * sizeof(uint16_t));
  return depth;
}

Status WriteDepthPng(const DepthImage& depth, const fs::path& path) {
  if (depth.counts.empty()) return InvalidArgumentError(fmt::format("{}: the depth image is empty", path.string()));
  const cv::Mat m(depth.height(), depth.width(), CV_16UC1, const_cast<uint16_t*>(depth.counts.data()));
  return Encode(m, path, {cv::IMWRITE_PNG_COMPRESSION, 1});
}

Result<ColorImage> ReadColorImage(const fs::path& path) {
  HOLOCAP_ASSIGN_OR_RETURN(cv::Mat m, Decode(path));
  if (m.type() != CV_8UC3)
    return InvalidArgumentError(
        fmt::format("{}: expected an 8-bit 3-channel colour image, got a {} image", path.string(), Describe(m)));
  ColorImage color(m.cols, m.rows);
  cv::Mat rgb(m.rows, m.cols, CV_8UC3, color.data());
  cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB);  // writes into color's storage
  return color;
}

Status WriteColorImage(const ColorImage& color, const fs::path& path, int jpeg_quality) {
  if (color.empty()) return InvalidArgumentError(fmt::format("{}: the colour image is empty", path.string()));
  const cv::Mat rgb(color.height(), color.width(), CV_8UC3, const_cast<Rgb8*>(color.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  return Encode(bgr, path, {cv::IMWRITE_PNG_COMPRESSION, 1, cv::IMWRITE_JPEG_QUALITY, jpeg_quality});
}

Result<Mask> ReadMaskPng(const fs::path& path) {
  HOLOCAP_ASSIGN_OR_RETURN(cv::Mat m, Decode(path));
  if (m.type() != CV_8UC1)
    return InvalidArgumentError(
        fmt::format("{}: expected an 8-bit single-channel mask PNG, got a {} image", path.string(), Describe(m)));
  Mask mask(m.cols, m.rows);
  for (int y = 0; y < m.rows; ++y) std::memcpy(&mask.at(0, y), m.ptr<uint8_t>(y), m.cols);
  return mask;
}

Status WriteMaskPng(const Mask& mask, const fs::path& path) {
  if (mask.empty()) return InvalidArgumentError(fmt::format("{}: the mask is empty", path.string()));
  const cv::Mat m(mask.height(), mask.width(), CV_8UC1, const_cast<uint8_t*>(mask.data()));
  return Encode(m, path, {cv::IMWRITE_PNG_COMPRESSION, 1});
}

Result<ImageShape> ProbeImage(const fs::path& path) {
  HOLOCAP_ASSIGN_OR_RETURN(cv::Mat m, Decode(path));
  return ImageShape{m.cols, m.rows, m.channels(), m.depth() == CV_16U ? 16 : m.depth() == CV_8U ? 8 : 0};
}

}  // namespace holocap::capture
