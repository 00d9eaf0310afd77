// OBJ + MTL + PNG writer: see obj_writer.h.
#include "atlas/obj_writer.h"

#include <fmt/format.h>

#include <filesystem>

#include "atlas/glb_writer.h"
#include "core/file_io.h"

namespace holocap::atlas {

Status WriteTexturedObj(const TriangleMesh& mesh, const std::string& path, int png_compression) {
  namespace fs = std::filesystem;
  if (mesh.triangles.empty()) return InvalidArgumentError(fmt::format("{}: the mesh has no triangles", path));
  const fs::path p(path);
  if (p.extension() != ".obj") return InvalidArgumentError(fmt::format("{}: an OBJ path must end in .obj", path));
  const bool textured = mesh.textured();
  const std::string stem = p.stem().string();
  if (textured) {
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<uint8_t> png, EncodePng(mesh.texture, png_compression));
    const fs::path png_path = fs::path(p).replace_extension(".png");
    HOLOCAP_RETURN_IF_ERROR(
        WriteFileAtomically(png_path.string(), std::string_view(reinterpret_cast<const char*>(png.data()), png.size())));
    const std::string mtl = fmt::format(
        "# holocap per-triangle atlas material\nnewmtl holocap\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd {}.png\n",
        stem);
    HOLOCAP_RETURN_IF_ERROR(WriteFileAtomically(fs::path(p).replace_extension(".mtl").string(), mtl));
  }
  std::string out;
  out.reserve(mesh.vertices.size() * 48 + mesh.triangles.size() * (textured ? 120 : 36));
  out += "# holocap mesh (metres, +Y up)\n";
  if (textured) out += fmt::format("mtllib {}.mtl\nusemtl holocap\n", stem);
  const bool colors = mesh.colors.size() == mesh.vertices.size();
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Eigen::Vector3f& v = mesh.vertices[i];
    if (colors) {
      const Rgb8& c = mesh.colors[i];
      out += fmt::format("v {:.6f} {:.6f} {:.6f} {:.4f} {:.4f} {:.4f}\n", v.x(), v.y(), v.z(), c.r / 255.0, c.g / 255.0,
                         c.b / 255.0);
    } else {
      out += fmt::format("v {:.6f} {:.6f} {:.6f}\n", v.x(), v.y(), v.z());
    }
  }
  if (textured)
    for (const Eigen::Vector2f& uv : mesh.corner_uvs) out += fmt::format("vt {:.7f} {:.7f}\n", uv.x(), 1.0f - uv.y());
  const bool normals = mesh.normals.size() == mesh.vertices.size();
  for (size_t i = 0; normals && i < mesh.normals.size(); ++i)
    out += fmt::format("vn {:.5f} {:.5f} {:.5f}\n", mesh.normals[i].x(), mesh.normals[i].y(), mesh.normals[i].z());
  for (size_t f = 0; f < mesh.triangles.size(); ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    out += 'f';
    for (int c = 0; c < 3; ++c) {
      const int v = t[c] + 1;
      if (textured && normals) out += fmt::format(" {}/{}/{}", v, 3 * f + c + 1, v);
      else if (textured) out += fmt::format(" {}/{}", v, 3 * f + c + 1);
      else if (normals) out += fmt::format(" {0}//{0}", v);
      else out += fmt::format(" {}", v);
    }
    out += '\n';
  }
  return WriteFileAtomically(path, out);
}

}  // namespace holocap::atlas
