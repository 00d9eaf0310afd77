// ReadTexturedObj: see obj_reader.h.
#include "atlas/obj_reader.h"

#include <fmt/format.h>

#include <charconv>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

namespace holocap::atlas {
namespace {

namespace fs = std::filesystem;

Status LineError(const std::string& path, int line, const std::string& what) {
  return InvalidArgumentError(fmt::format("{}:{}: {}", path, line, what));
}

// One corner "v[/vt][/vn]" → 0-based indices (−1 when absent). Negative OBJ indices count back.
bool ParseCorner(const std::string& s, size_t nv, size_t nt, size_t nn, int* v, int* t, int* n) {
  *v = *t = *n = -1;
  int idx[3] = {0, 0, 0};
  bool have[3] = {false, false, false};
  size_t part = 0, start = 0;
  for (size_t i = 0; i <= s.size(); ++i) {
    if (i == s.size() || s[i] == '/') {
      if (part > 2) return false;
      if (i > start) {
        const auto r = std::from_chars(s.data() + start, s.data() + i, idx[part]);
        if (r.ec != std::errc() || r.ptr != s.data() + i || idx[part] == 0) return false;
        have[part] = true;
      }
      ++part;
      start = i + 1;
    }
  }
  if (!have[0]) return false;
  const size_t counts[3] = {nv, nt, nn};
  int* outs[3] = {v, t, n};
  for (int k = 0; k < 3; ++k) {
    if (!have[k]) continue;
    const long long i = idx[k] > 0 ? idx[k] - 1 : static_cast<long long>(counts[k]) + idx[k];
    if (i < 0 || i >= static_cast<long long>(counts[k])) return false;
    *outs[k] = static_cast<int>(i);
  }
  return true;
}

Result<ColorImage> ReadImage(const fs::path& path) {
  cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_COLOR);
  if (bgr.empty()) return NotFoundError(fmt::format("{}: cannot read the texture image", path.string()));
  ColorImage img(bgr.cols, bgr.rows);
  cv::Mat rgb(bgr.rows, bgr.cols, CV_8UC3, img.data());
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return img;
}

Result<fs::path> TextureOfMtl(const fs::path& mtl) {
  std::ifstream in(mtl);
  if (!in) return NotFoundError(fmt::format("{}: the material file named by mtllib is missing", mtl.string()));
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    if (key != "map_Kd") continue;
    std::string file;
    std::getline(ls >> std::ws, file);
    while (!file.empty() && (file.back() == '\r' || file.back() == ' ')) file.pop_back();
    if (file.empty()) return LineError(mtl.string(), number, "map_Kd names no file");
    return mtl.parent_path() / file;
  }
  return NotFoundError(fmt::format("{}: no map_Kd (a textured OBJ's material needs its texture image)", mtl.string()));
}

}  // namespace

Result<TriangleMesh> ReadTexturedObj(const std::string& path) {
  std::ifstream in(path);
  if (!in) return NotFoundError(fmt::format("{}: cannot open the OBJ file", path));
  TriangleMesh mesh;
  std::vector<Eigen::Vector2f> vts;
  std::vector<Eigen::Vector3f> vns;
  std::vector<int> vertex_normal;  // vn index per vertex
  std::vector<Eigen::Vector2f> uvs;
  bool any_uv = false, all_uv = true;
  std::string mtllib, line;
  int number = 0;
  bool colored = false;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    if (key == "v") {
      double x, y, z;
      if (!(ls >> x >> y >> z)) return LineError(path, number, "'v' needs three coordinates");
      mesh.vertices.emplace_back(x, y, z);
      double r, g, b;
      if (ls >> r >> g >> b) {
        if (mesh.vertices.size() == 1) colored = true;
        if (!colored) return LineError(path, number, "vertex colour on some vertices only");
        auto q = [](double c) { return static_cast<uint8_t>(std::clamp(c * 255.0 + 0.5, 0.0, 255.0)); };
        mesh.colors.push_back(Rgb8{q(r), q(g), q(b)});
      } else if (colored) {
        return LineError(path, number, "vertex colour on some vertices only");
      }
    } else if (key == "vt") {
      double u, v;
      if (!(ls >> u >> v)) return LineError(path, number, "'vt' needs u and v");
      vts.emplace_back(static_cast<float>(u), static_cast<float>(1.0 - v));
    } else if (key == "vn") {
      double x, y, z;
      if (!(ls >> x >> y >> z)) return LineError(path, number, "'vn' needs three components");
      vns.emplace_back(x, y, z);
    } else if (key == "f") {
      std::string c[4];
      int n = 0;
      while (n < 4 && ls >> c[n]) ++n;
      if (n != 3)
        return LineError(path, number, n > 3 ? "only triangles are supported (triangulate the mesh first)"
                                             : "'f' needs three corners");
      Eigen::Vector3i tri;
      for (int k = 0; k < 3; ++k) {
        int v, t, nn;
        if (!ParseCorner(c[k], mesh.vertices.size(), vts.size(), vns.size(), &v, &t, &nn))
          return LineError(path, number, fmt::format("corner '{}' is malformed or indexes past what is defined", c[k]));
        tri[k] = v;
        if (t >= 0) {
          any_uv = true;
          uvs.push_back(vts[t]);
        } else {
          all_uv = false;
          uvs.emplace_back(0.0f, 0.0f);
        }
        if (nn >= 0) {
          vertex_normal.resize(mesh.vertices.size(), -1);
          vertex_normal[v] = nn;
        }
      }
      mesh.triangles.push_back(tri);
    } else if (key == "mtllib") {
      std::getline(ls >> std::ws, mtllib);
    }
  }
  if (mesh.triangles.empty()) return InvalidArgumentError(fmt::format("{}: no triangles", path));
  if (!vertex_normal.empty()) {
    vertex_normal.resize(mesh.vertices.size(), -1);
    mesh.normals.assign(mesh.vertices.size(), Eigen::Vector3f::Zero());
    for (size_t i = 0; i < mesh.vertices.size(); ++i)
      if (vertex_normal[i] >= 0) mesh.normals[i] = vns[vertex_normal[i]].normalized();
  }
  if (any_uv) {
    if (!all_uv) return InvalidArgumentError(fmt::format("{}: some triangle corners have texture coordinates, others not", path));
    if (mtllib.empty()) return InvalidArgumentError(fmt::format("{}: texture coordinates but no mtllib", path));
    HOLOCAP_ASSIGN_OR_RETURN(fs::path tex, TextureOfMtl(fs::path(path).parent_path() / mtllib));
    HOLOCAP_ASSIGN_OR_RETURN(mesh.texture, ReadImage(tex));
    mesh.corner_uvs = std::move(uvs);
  }
  return mesh;
}

}  // namespace holocap::atlas
