#include "capture/simulator/md2_subject.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>

namespace holocap::capture {
namespace {

struct Md2Header {
  int32_t ident, version, skin_width, skin_height, frame_size, num_skins, num_xyz, num_st, num_tris,
      num_glcmds, num_frames, ofs_skins, ofs_st, ofs_tris, ofs_frames, ofs_glcmds, ofs_end;
};
static_assert(sizeof(Md2Header) == 17 * 4);

}  // namespace

Result<std::unique_ptr<Md2Subject>> Md2Subject::Load(const std::filesystem::path& path) {
  const std::string file = path.string();
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(fmt::format("{}: cannot open MD2 file; check --subject md2:PATH", file));
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const int64_t size = static_cast<int64_t>(bytes.size());
  Md2Header h;
  if (size < static_cast<int64_t>(sizeof(h)))
    return DataLossError(fmt::format("{}: {} bytes is shorter than the 68-byte MD2 header", file, size));
  std::memcpy(&h, bytes.data(), sizeof(h));
  if (std::memcmp(&h.ident, "IDP2", 4) != 0 || h.version != 8)
    return InvalidArgumentError(fmt::format("{}: not an MD2 file (magic 'IDP2', version 8 expected)", file));
  auto check = [&](const char* field, int64_t count, int64_t offset, int64_t elem) -> Status {
    if (count < 0 || offset < 0 || offset + count * elem > size)
      return DataLossError(fmt::format("{}: header field {}: {} records at offset {} run past the end of the "
                                       "{}-byte file (truncated or corrupt)", file, field, count, offset, size));
    return OkStatus();
  };
  if (h.num_xyz <= 0 || h.num_tris <= 0 || h.num_frames <= 0 || h.num_st <= 0 || h.skin_width <= 0 || h.skin_height <= 0)
    return DataLossError(fmt::format("{}: header has no vertices, triangles, frames or texture coordinates", file));
  if (h.frame_size != 40 + 4 * h.num_xyz)
    return DataLossError(fmt::format("{}: header field framesize = {} but {} vertices need {}", file, h.frame_size,
                                     h.num_xyz, 40 + 4 * h.num_xyz));
  HOLOCAP_RETURN_IF_ERROR(check("num_skins/ofs_skins", h.num_skins, h.ofs_skins, 64));
  HOLOCAP_RETURN_IF_ERROR(check("num_st/ofs_st", h.num_st, h.ofs_st, 4));
  HOLOCAP_RETURN_IF_ERROR(check("num_tris/ofs_tris", h.num_tris, h.ofs_tris, 12));
  HOLOCAP_RETURN_IF_ERROR(check("num_frames/ofs_frames", h.num_frames, h.ofs_frames, h.frame_size));

  auto s = std::unique_ptr<Md2Subject>(new Md2Subject());
  s->name_ = path.stem().string();
  const char* base = bytes.data();
  // Texture coordinates (int16 s, t in skin pixels).
  std::vector<Eigen::Vector2f> st(h.num_st);
  for (int i = 0; i < h.num_st; ++i) {
    int16_t v[2];
    std::memcpy(v, base + h.ofs_st + 4 * i, 4);
    st[i] = {(v[0] + 0.5f) / h.skin_width, (v[1] + 0.5f) / h.skin_height};
  }
  // Triangles over (xyz, st) corner pairs.
  std::map<std::pair<int, int>, int> corner_index;
  std::vector<int> corner_xyz;
  for (int t = 0; t < h.num_tris; ++t) {
    uint16_t v[6];
    std::memcpy(v, base + h.ofs_tris + 12 * t, 12);
    Eigen::Vector3i tri;
    for (int k = 0; k < 3; ++k) {
      if (v[k] >= h.num_xyz || v[3 + k] >= h.num_st)
        return DataLossError(fmt::format("{}: triangle {} corner {} indexes vertex {} / texcoord {} beyond {} / {}", file,
                                         t, k, v[k], v[3 + k], h.num_xyz, h.num_st));
      auto [it, fresh] = corner_index.try_emplace({v[k], v[3 + k]}, static_cast<int>(corner_xyz.size()));
      if (fresh) {
        corner_xyz.push_back(v[k]);
        s->uvs_.push_back(st[v[3 + k]]);
      }
      tri[k] = it->second;
    }
    s->triangles_.push_back(tri);
  }
  const size_t nv = corner_xyz.size();
  s->num_vertices_ = nv;
  s->num_frames_ = h.num_frames;
  s->key_positions_.resize(static_cast<size_t>(h.num_frames) * nv);
  std::vector<Eigen::Vector3f> frame_xyz(h.num_xyz);
  for (int f = 0; f < h.num_frames; ++f) {
    const char* fr = base + h.ofs_frames + static_cast<int64_t>(f) * h.frame_size;
    float scale[3], translate[3];
    std::memcpy(scale, fr, 12);
    std::memcpy(translate, fr + 12, 12);
    const unsigned char* verts = reinterpret_cast<const unsigned char*>(fr + 40);
    for (int i = 0; i < h.num_xyz; ++i) {
      const float x = verts[4 * i] * scale[0] + translate[0];
      const float y = verts[4 * i + 1] * scale[1] + translate[1];
      const float z = verts[4 * i + 2] * scale[2] + translate[2];
      frame_xyz[i] = {x, z, -y};
    }
    for (size_t c = 0; c < nv; ++c) s->key_positions_[f * nv + c] = frame_xyz[corner_xyz[c]];
  }
  // Skin.
  std::vector<std::filesystem::path> candidates;
  if (h.num_skins > 0) {
    char name[65] = {};
    std::memcpy(name, base + h.ofs_skins, 64);
    candidates.push_back(path.parent_path() / std::filesystem::path(name).filename());
  }
  for (const char* ext : {".bmp", ".png", ".jpg", ".pcx"}) candidates.push_back(path.parent_path() / (path.stem().string() + ext));
  for (const auto& c : candidates) {
    if (!std::filesystem::is_regular_file(c)) continue;
    cv::Mat img;
    try {
      img = cv::imread(c.string(), cv::IMREAD_COLOR);
    } catch (const cv::Exception&) {
      continue;
    }
    if (img.empty()) continue;
    s->texture_ = ColorImage(img.cols, img.rows);
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x) {
        const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
        s->texture_.at(x, y) = {p[2], p[1], p[0]};
      }
    break;
  }
  if (s->texture_.empty()) {
    spdlog::warn("{}: no readable skin texture found beside the model; rendering it grey", file);
    s->uvs_.clear();
  } else {
    s->triangle_textured_.assign(s->triangles_.size(), 1);
  }
  HOLOCAP_RETURN_IF_ERROR(s->FinishLoading().WithContext(file));
  return s;
}

void Md2Subject::RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const {
  const size_t nv = num_vertices_;
  positions->resize(nv);
  double f = std::fmod(t_s * kFramesPerSecond, static_cast<double>(num_frames_));
  if (f < 0) f += num_frames_;
  const int f0 = std::min(static_cast<int>(f), num_frames_ - 1);
  const int f1 = (f0 + 1) % num_frames_;
  const float u = static_cast<float>(f - f0);
  for (size_t i = 0; i < nv; ++i)
    (*positions)[i] = (1 - u) * key_positions_[f0 * nv + i] + u * key_positions_[f1 * nv + i];
}

}  // namespace holocap::capture
