// Image types: a dense row-major 2D array, plus depth (uint16 counts with a unit in metres),
// colour (8-bit sRGB, RGB order) and foreground masks.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace holocap {

template <class T>
class Image {
 public:
  Image() = default;
  Image(int width, int height, T fill = T{})
      : width_(width), height_(height), data_(static_cast<size_t>(width) * height, fill) {}

  int width() const { return width_; }
  int height() const { return height_; }
  size_t size() const { return data_.size(); }
  bool empty() const { return data_.empty(); }

  // (x, y): column, row. No bounds check in release; see InBounds().
  T& at(int x, int y) { return data_[static_cast<size_t>(y) * width_ + x]; }
  const T& at(int x, int y) const { return data_[static_cast<size_t>(y) * width_ + x]; }
  bool InBounds(int x, int y) const { return x >= 0 && y >= 0 && x < width_ && y < height_; }

  T* data() { return data_.data(); }
  const T* data() const { return data_.data(); }
  std::vector<T>& pixels() { return data_; }
  const std::vector<T>& pixels() const { return data_; }

 private:
  int width_ = 0;
  int height_ = 0;
  std::vector<T> data_;
};

struct Rgb8 {
  uint8_t r = 0, g = 0, b = 0;
  friend bool operator==(const Rgb8&, const Rgb8&) = default;
};
static_assert(sizeof(Rgb8) == 3);

// Depth in sensor counts; metres = count * unit_m. 0 means "no data".
struct DepthImage {
  Image<uint16_t> counts;
  double unit_m = 0.001;

  int width() const { return counts.width(); }
  int height() const { return counts.height(); }
  bool Valid(int x, int y) const { return counts.at(x, y) != 0; }
  double DepthM(int x, int y) const { return counts.at(x, y) * unit_m; }
};

using ColorImage = Image<Rgb8>;
using Mask = Image<uint8_t>;  // non-zero = foreground

}  // namespace holocap
