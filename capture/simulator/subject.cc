#include "capture/simulator/subject.h"

#include <Eigen/Geometry>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "capture/simulator/gltf_subject.h"
#include "capture/simulator/md2_subject.h"
#include "capture/simulator/mesh_subject.h"

namespace holocap::capture {

void Subject::PositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const {
  RawPositionsAt(t_s, positions);
  for (Eigen::Vector3f& p : *positions) p = scale_ * p + offset_;
}

TriangleMesh Subject::MeshAt(double t_s) const {
  TriangleMesh mesh;
  PositionsAt(t_s, &mesh.vertices);
  mesh.triangles = triangles_;
  ComputeVertexNormals(mesh.vertices, mesh.triangles, &mesh.normals);
  mesh.colors = vertex_colors_;
  return mesh;
}

namespace {

// Bilinear lookup in one level, texel centres at (i + 0.5) / w, wrap-around.
Eigen::Vector3f Bilinear(const ColorImage& texture, const Eigen::Vector2f& uv) {
  const int w = texture.width(), h = texture.height();
  // Texel centres at (i + 0.5) / w; wrap-around.
  const float fx = uv.x() * w - 0.5f, fy = uv.y() * h - 0.5f;
  const float x0f = std::floor(fx), y0f = std::floor(fy);
  const float ax = fx - x0f, ay = fy - y0f;
  // The modulo only off the common path (uv inside [0, 1)).
  auto wrap = [](int v, int n) {
    if (v >= 0 && v < n) return v;
    v %= n;
    return v < 0 ? v + n : v;
  };
  const int x0 = wrap(static_cast<int>(x0f), w), x1 = x0 + 1 < w ? x0 + 1 : 0;
  const int y0 = wrap(static_cast<int>(y0f), h), y1 = y0 + 1 < h ? y0 + 1 : 0;
  auto px = [&](int x, int y) {
    const Rgb8& p = texture.at(x, y);
    return Eigen::Vector3f(p.r, p.g, p.b);
  };
  return (1 - ay) * ((1 - ax) * px(x0, y0) + ax * px(x1, y0)) + ay * ((1 - ax) * px(x0, y1) + ax * px(x1, y1));
}

// The next mip level: 2×2 box average (the last row / column of an odd size is used twice).
ColorImage Halve(const ColorImage& in) {
  const int w = std::max(1, in.width() / 2), h = std::max(1, in.height() / 2);
  ColorImage out(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      int sum[3] = {0, 0, 0};
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const Rgb8& p = in.at(std::min(2 * x + dx, in.width() - 1), std::min(2 * y + dy, in.height() - 1));
          sum[0] += p.r, sum[1] += p.g, sum[2] += p.b;
        }
      out.at(x, y) = {static_cast<uint8_t>((sum[0] + 2) / 4), static_cast<uint8_t>((sum[1] + 2) / 4),
                      static_cast<uint8_t>((sum[2] + 2) / 4)};
    }
  return out;
}

}  // namespace

Eigen::Vector3f Subject::SampleTexture(const Eigen::Vector2f& uv) const { return Bilinear(texture_, uv); }

Eigen::Vector3f Subject::SampleTexture(const Eigen::Vector2f& uv, float texels_per_pixel) const {
  if (!(texels_per_pixel > 1.0f) || mips_.empty()) return Bilinear(texture_, uv);
  const float lod = std::min(std::log2(texels_per_pixel), static_cast<float>(mips_.size()));
  const int l0 = static_cast<int>(lod);
  const float a = lod - static_cast<float>(l0);
  auto level = [&](int l) -> const ColorImage& { return l == 0 ? texture_ : mips_[std::min<size_t>(l, mips_.size()) - 1]; };
  const Eigen::Vector3f c0 = Bilinear(level(l0), uv);
  if (a <= 0.0f || l0 >= static_cast<int>(mips_.size())) return c0;
  return (1 - a) * c0 + a * Bilinear(level(l0 + 1), uv);
}

Eigen::Vector3f Subject::SampleTexture(const Eigen::Vector2f& uv, const Eigen::Vector2f& dx_texels,
                                       const Eigen::Vector2f& dy_texels) const {
  const float lx = dx_texels.norm(), ly = dy_texels.norm();
  const float major = std::max(lx, ly), minor = std::min(lx, ly);
  if (!(major > 1.0f) || mips_.empty()) return Bilinear(texture_, uv);
  // Probes along the major axis, each filtered over major / n texels (at least the minor axis).
  const int n = std::clamp(static_cast<int>(std::ceil(major / std::max(minor, 1e-6f))), 1, kMaxAnisotropy);
  const Eigen::Vector2f axis_uv = (lx >= ly ? dx_texels : dy_texels).cwiseQuotient(
      Eigen::Vector2f(static_cast<float>(texture_.width()), static_cast<float>(texture_.height())));
  const float texels = std::max(minor, major / static_cast<float>(n));
  Eigen::Vector3f sum = Eigen::Vector3f::Zero();
  for (int i = 0; i < n; ++i) {
    const float t = (static_cast<float>(i) + 0.5f) / static_cast<float>(n) - 0.5f;
    sum += SampleTexture(uv + t * axis_uv, texels);
  }
  return sum / static_cast<float>(n);
}

Status Subject::FinishLoading(double size_m) {
  if (num_vertices_ == 0 || triangles_.empty()) return InvalidArgumentError("the subject has no triangles");
  for (const Eigen::Vector3i& t : triangles_)
    for (int k = 0; k < 3; ++k)
      if (t[k] < 0 || static_cast<size_t>(t[k]) >= num_vertices_)
        return InvalidArgumentError(fmt::format("triangle index {} out of range ({} vertices)", t[k], num_vertices_));
  if (vertex_colors_.size() != num_vertices_) vertex_colors_.resize(num_vertices_, Rgb8{200, 200, 200});
  if (triangle_textured_.size() != triangles_.size()) triangle_textured_.resize(triangles_.size(), 0);
  if (texture_.empty()) uvs_.clear();
  if (uvs_.empty()) std::fill(triangle_textured_.begin(), triangle_textured_.end(), 0);

  std::vector<Eigen::Vector3f> rest;
  RawPositionsAt(0.0, &rest);
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::max());
  Eigen::Vector3f hi = -lo;
  for (const Eigen::Vector3f& p : rest) {
    if (!p.allFinite()) return InvalidArgumentError("a vertex position is not finite");
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const float extent = (hi - lo).maxCoeff();
  if (!(extent > 0)) return InvalidArgumentError("the subject's rest shape is degenerate (zero size)");
  if (fit_to_stage_) {
    scale_ = static_cast<float>(size_m / extent);
    offset_ = Eigen::Vector3f(-scale_ * 0.5f * (lo.x() + hi.x()), -scale_ * lo.y(), -scale_ * 0.5f * (lo.z() + hi.z()));
  }

  // Orientation: the signed volume of a closed, outward-facing (counter-clockwise) mesh is
  // positive. Flip everything when it is negative (assets with clockwise winding).
  double volume = 0;
  for (const Eigen::Vector3i& t : triangles_)
    volume += rest[t[0]].cast<double>().dot(rest[t[1]].cast<double>().cross(rest[t[2]].cast<double>()));
  if (volume < 0)
    for (Eigen::Vector3i& t : triangles_) std::swap(t[1], t[2]);

  mips_.clear();
  if (!texture_.empty())
    for (const ColorImage* prev = &texture_; prev->width() > 1 || prev->height() > 1; prev = &mips_.back())
      mips_.push_back(Halve(*prev));

  // Vertex colours of textured vertices from the texture.
  if (!uvs_.empty()) {
    std::vector<uint8_t> textured_vertex(num_vertices_, 0);
    for (size_t f = 0; f < triangles_.size(); ++f)
      if (triangle_textured_[f])
        for (int k = 0; k < 3; ++k) textured_vertex[triangles_[f][k]] = 1;
    for (size_t i = 0; i < num_vertices_; ++i) {
      if (!textured_vertex[i]) continue;
      const Eigen::Vector3f c = SampleTexture(uvs_[i]);
      vertex_colors_[i] = {static_cast<uint8_t>(c.x() + 0.5f), static_cast<uint8_t>(c.y() + 0.5f),
                           static_cast<uint8_t>(c.z() + 0.5f)};
    }
  }
  return OkStatus();
}

void ComputeVertexNormals(std::span<const Eigen::Vector3f> vertices, std::span<const Eigen::Vector3i> triangles,
                          std::vector<Eigen::Vector3f>* normals) {
  normals->assign(vertices.size(), Eigen::Vector3f::Zero());
  for (const Eigen::Vector3i& t : triangles) {
    const Eigen::Vector3f n = (vertices[t[1]] - vertices[t[0]]).cross(vertices[t[2]] - vertices[t[0]]);
    for (int k = 0; k < 3; ++k) (*normals)[t[k]] += n;
  }
  for (Eigen::Vector3f& n : *normals) {
    const float len = n.norm();
    n = len > 0 ? Eigen::Vector3f(n / len) : Eigen::Vector3f(0, 1, 0);
  }
}

namespace {

std::filesystem::path Resolve(const std::string& path, const std::filesystem::path& source_dir) {
  const std::filesystem::path p(path);
  if (p.is_absolute() || std::filesystem::exists(p) || source_dir.empty()) return p;
  const std::filesystem::path in_source = source_dir / p;
  return std::filesystem::exists(in_source) ? in_source : p;
}

constexpr const char* kSpecHelp =
    "valid subjects: cesiumman | gltf:PATH[:ANIMATION] | mesh:PATH:MOTION (MOTION one of bend, twist, bulge, "
    "fast, contact, spin, rigid) | md2:PATH";

}  // namespace

Result<std::unique_ptr<Subject>> MakeSubject(const std::string& spec, const std::filesystem::path& source_dir) {
  if (spec == "cesiumman" || spec.empty()) {
    const auto path = Resolve("configs/subjects/cesiumman/CesiumMan.glb", source_dir);
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<GltfSubject> s, GltfSubject::Load(path));
    return std::unique_ptr<Subject>(std::move(s));
  }
  const size_t colon = spec.find(':');
  if (colon == std::string::npos)
    return InvalidArgumentError(fmt::format("--subject '{}': unknown subject; {}", spec, kSpecHelp));
  const std::string kind = spec.substr(0, colon);
  std::string rest = spec.substr(colon + 1);
  // The last ':'-separated field is an option (animation or motion) when it names no file.
  auto split_last = [&](std::string* path, std::string* option) {
    const size_t c = rest.rfind(':');
    if (c == std::string::npos || std::filesystem::exists(Resolve(rest, source_dir))) {
      *path = rest;
      option->clear();
    } else {
      *path = rest.substr(0, c);
      *option = rest.substr(c + 1);
    }
  };
  if (kind == "gltf") {
    std::string path, animation;
    split_last(&path, &animation);
    if (path.empty()) return InvalidArgumentError(fmt::format("--subject '{}': missing PATH; {}", spec, kSpecHelp));
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<GltfSubject> s, GltfSubject::Load(Resolve(path, source_dir), animation));
    return std::unique_ptr<Subject>(std::move(s));
  }
  if (kind == "mesh") {
    std::string path, motion;
    split_last(&path, &motion);
    if (path.empty() || motion.empty())
      return InvalidArgumentError(fmt::format("--subject '{}': expected mesh:PATH:MOTION; {}", spec, kSpecHelp));
    HOLOCAP_ASSIGN_OR_RETURN(ProceduralMotion m, ParseProceduralMotion(motion));
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<MeshSubject> s, MeshSubject::Load(Resolve(path, source_dir), m));
    return std::unique_ptr<Subject>(std::move(s));
  }
  if (kind == "md2") {
    if (rest.empty()) return InvalidArgumentError(fmt::format("--subject '{}': missing PATH; {}", spec, kSpecHelp));
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<Md2Subject> s, Md2Subject::Load(Resolve(rest, source_dir)));
    return std::unique_ptr<Subject>(std::move(s));
  }
  return InvalidArgumentError(fmt::format("--subject '{}': unknown kind '{}'; {}", spec, kind, kSpecHelp));
}

}  // namespace holocap::capture
