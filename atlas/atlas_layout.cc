// AtlasLayout: see atlas_layout.h.
#include "atlas/atlas_layout.h"

#include <fmt/format.h>

#include <cmath>

namespace holocap::atlas {
namespace {

int NextPowerOfTwo(int64_t v) {
  int p = 1;
  while (p < v) p *= 2;
  return p;
}

}  // namespace

Status AtlasLayoutOptions::Validate() const {
  if (square_texels < 4 || square_texels > 256)
    return InvalidArgumentError(fmt::format(
        "atlas.square_texels = {}: must be in [4, 256] (a pair's square side in texels; 8 is the default)",
        square_texels));
  if (max_atlas_size < square_texels || max_atlas_size > 16384)
    return InvalidArgumentError(fmt::format("atlas.max_atlas_size = {}: must be in [square_texels, 16384]",
                                            max_atlas_size));
  if (atlas_size != 0 && (atlas_size < square_texels || atlas_size > 16384))
    return InvalidArgumentError(fmt::format(
        "atlas.atlas_size = {}: must be 0 (sized to the mesh) or in [square_texels, 16384]", atlas_size));
  return OkStatus();
}

Result<AtlasLayout> AtlasLayout::For(int64_t num_triangles, const AtlasLayoutOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  if (num_triangles <= 0) return InvalidArgumentError("AtlasLayout: the mesh has no triangles");
  AtlasLayout l;
  l.square = options.square_texels;
  l.num_triangles = num_triangles;
  const int64_t pairs = l.num_pairs();
  if (options.atlas_size != 0) {
    l.width = options.atlas_size;
  } else {
    const int64_t side = static_cast<int64_t>(std::ceil(std::sqrt(static_cast<double>(pairs))));
    l.width = NextPowerOfTwo(side * l.square);
    if (l.width > options.max_atlas_size) l.width = options.max_atlas_size;
  }
  l.squares_per_row = l.width / l.square;
  const int64_t rows = (pairs + l.squares_per_row - 1) / l.squares_per_row;
  const int64_t max_height = options.atlas_size != 0 ? options.atlas_size : options.max_atlas_size;
  if (rows * l.square > max_height) {
    const int64_t capacity = 2LL * l.squares_per_row * (max_height / l.square);
    return ResourceExhaustedError(fmt::format(
        "atlas: {} triangles do not fit a {}x{} atlas of {}-texel squares (capacity {} triangles); "
        "simplify the mesh (reconstruct.max_triangles), lower atlas.square_texels or raise "
        "atlas.{}",
        num_triangles, l.width, max_height, l.square, capacity,
        options.atlas_size != 0 ? "atlas_size" : "max_atlas_size"));
  }
  l.height = options.atlas_size != 0 ? options.atlas_size : NextPowerOfTwo(rows * l.square);
  return l;
}

Eigen::Vector2f AtlasLayout::CornerTexel(int64_t t, int c) const {
  const int64_t p = t / 2;
  const float ox = static_cast<float>((p % squares_per_row) * square);
  const float oy = static_cast<float>((p / squares_per_row) * square);
  const float s = static_cast<float>(square), e = kInset;
  Eigen::Vector2f q;
  if (t % 2 == 0) {  // A
    q = c == 0 ? Eigen::Vector2f(1.5f + 2 * e, 0.5f + e)
               : c == 1 ? Eigen::Vector2f(s - 0.5f - e, 0.5f + e) : Eigen::Vector2f(s - 0.5f - e, s - 1.5f - 2 * e);
  } else {  // B
    q = c == 0 ? Eigen::Vector2f(0.5f + e, 2.5f + 2 * e)
               : c == 1 ? Eigen::Vector2f(0.5f + e, s - 0.5f - e) : Eigen::Vector2f(s - 2.5f - 2 * e, s - 0.5f - e);
  }
  return q + Eigen::Vector2f(ox, oy);
}

int64_t AtlasLayout::TexelOwner(int x, int y) const {
  if (x < 0 || y < 0 || x >= squares_per_row * square || y >= height) return -1;
  const int64_t p = static_cast<int64_t>(y / square) * squares_per_row + x / square;
  const int i = x % square, j = y % square;
  const int64_t t = 2 * p + (i >= j ? 0 : 1);
  return t < num_triangles ? t : -1;
}

void AtlasLayout::CornerUvs(std::vector<Eigen::Vector2f>* uvs) const {
  uvs->resize(static_cast<size_t>(3 * num_triangles));
  const Eigen::Vector2f scale(1.0f / width, 1.0f / height);
  for (int64_t t = 0; t < num_triangles; ++t)
    for (int c = 0; c < 3; ++c) (*uvs)[3 * t + c] = CornerTexel(t, c).cwiseProduct(scale);
}

}  // namespace holocap::atlas
