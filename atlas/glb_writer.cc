// Draco GLB writer: see glb_writer.h.
#include "atlas/glb_writer.h"

#include <draco/io/gltf_encoder.h>
#include <draco/material/material.h>
#include <draco/mesh/triangle_soup_mesh_builder.h>
#include <draco/texture/texture.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/file_io.h"

namespace holocap::atlas {

Status GlbOptions::Validate() const {
  if (compression_level < 0 || compression_level > 10)
    return InvalidArgumentError(fmt::format("glb.compression_level = {}: must be in [0, 10]", compression_level));
  if (position_bits < 8 || position_bits > 30)
    return InvalidArgumentError(fmt::format("glb.position_bits = {}: must be in [8, 30]", position_bits));
  if (png_compression < 0 || png_compression > 9)
    return InvalidArgumentError(fmt::format("glb.png_compression = {}: must be in [0, 9]", png_compression));
  return OkStatus();
}

Result<std::vector<uint8_t>> EncodePng(const ColorImage& image, int png_compression) {
  if (image.empty()) return InvalidArgumentError("EncodePng: empty image");
  const cv::Mat rgb(image.height(), image.width(), CV_8UC3, const_cast<Rgb8*>(image.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uint8_t> png;
  if (!cv::imencode(".png", bgr, png, {cv::IMWRITE_PNG_COMPRESSION, png_compression}))
    return InternalError(fmt::format("EncodePng: OpenCV could not encode a {}x{} PNG", image.width(), image.height()));
  return png;
}

Result<std::vector<uint8_t>> EncodeDracoGlb(const TriangleMesh& mesh, const GlbOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  const size_t nv = mesh.vertices.size(), nf = mesh.triangles.size();
  if (nf == 0) return InvalidArgumentError("EncodeDracoGlb: the mesh has no triangles");
  const bool normals = !mesh.normals.empty();
  const bool textured = mesh.textured();
  const bool colors = !textured && !mesh.colors.empty();
  if (normals && mesh.normals.size() != nv)
    return InvalidArgumentError(fmt::format("EncodeDracoGlb: {} normals for {} vertices", mesh.normals.size(), nv));
  if (colors && mesh.colors.size() != nv)
    return InvalidArgumentError(fmt::format("EncodeDracoGlb: {} colours for {} vertices", mesh.colors.size(), nv));
  if (!mesh.corner_uvs.empty() && !textured)
    return InvalidArgumentError(fmt::format("EncodeDracoGlb: {} corner UVs for {} triangles and a {}x{} texture; a "
                                            "textured mesh needs 3 UVs per triangle and a texture",
                                            mesh.corner_uvs.size(), nf, mesh.texture.width(), mesh.texture.height()));

  draco::TriangleSoupMeshBuilder builder;
  builder.Start(static_cast<int>(nf));
  const int pos = builder.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
  const int nrm = normals ? builder.AddAttribute(draco::GeometryAttribute::NORMAL, 3, draco::DT_FLOAT32) : -1;
  const int tex = textured ? builder.AddAttribute(draco::GeometryAttribute::TEX_COORD, 2, draco::DT_FLOAT32) : -1;
  const int col = colors ? builder.AddAttribute(draco::GeometryAttribute::COLOR, 3, draco::DT_UINT8) : -1;
  for (size_t f = 0; f < nf; ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    for (int c = 0; c < 3; ++c)
      if (t[c] < 0 || static_cast<size_t>(t[c]) >= nv)
        return InvalidArgumentError(
            fmt::format("EncodeDracoGlb: triangle {} has vertex index {} outside [0, {})", f, t[c], nv));
    const draco::FaceIndex fi(static_cast<uint32_t>(f));
    builder.SetAttributeValuesForFace(pos, fi, mesh.vertices[t[0]].data(), mesh.vertices[t[1]].data(),
                                      mesh.vertices[t[2]].data());
    if (normals)
      builder.SetAttributeValuesForFace(nrm, fi, mesh.normals[t[0]].data(), mesh.normals[t[1]].data(),
                                        mesh.normals[t[2]].data());
    if (textured) {
      // Draco keeps texcoords with v up (as OBJ) and its glTF encoder writes 1 − v: hand it 1 − v.
      const Eigen::Vector2f uv[3] = {{mesh.corner_uvs[3 * f].x(), 1.0f - mesh.corner_uvs[3 * f].y()},
                                     {mesh.corner_uvs[3 * f + 1].x(), 1.0f - mesh.corner_uvs[3 * f + 1].y()},
                                     {mesh.corner_uvs[3 * f + 2].x(), 1.0f - mesh.corner_uvs[3 * f + 2].y()}};
      builder.SetAttributeValuesForFace(tex, fi, uv[0].data(), uv[1].data(), uv[2].data());
    }
    if (colors)
      builder.SetAttributeValuesForFace(col, fi, &mesh.colors[t[0]], &mesh.colors[t[1]], &mesh.colors[t[2]]);
  }
  std::unique_ptr<draco::Mesh> dm = builder.Finalize();
  if (!dm) return InternalError("EncodeDracoGlb: Draco's mesh builder failed");

  draco::Material* material = dm->GetMaterialLibrary().MutableMaterial(0);
  material->SetName("holocap");
  material->SetMetallicFactor(0.0f);
  material->SetRoughnessFactor(1.0f);
  material->SetDoubleSided(false);
  if (textured) {
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<uint8_t> png, EncodePng(mesh.texture, options.png_compression));
    auto texture = std::make_unique<draco::Texture>();
    texture->source_image().MutableEncodedData() = std::move(png);
    texture->source_image().set_mime_type("image/png");
    material->SetTextureMap(std::move(texture), draco::TextureMap::COLOR,
                            draco::TextureMap::WrappingMode(draco::TextureMap::CLAMP_TO_EDGE), 0);
    draco::TextureMap* map = material->GetTextureMapByType(draco::TextureMap::COLOR);
    if (map == nullptr) return InternalError("EncodeDracoGlb: Draco dropped the baseColor texture map");
    map->SetProperties(draco::TextureMap::COLOR, draco::TextureMap::WrappingMode(draco::TextureMap::CLAMP_TO_EDGE), 0,
                       draco::TextureMap::LINEAR, draco::TextureMap::LINEAR);
  }

  dm->SetCompressionEnabled(true);
  draco::DracoCompressionOptions& co = dm->GetCompressionOptions();
  co.compression_level = options.compression_level;
  co.quantization_position.SetQuantizationBits(options.position_bits);
  co.quantization_bits_normal = 8;
  co.quantization_bits_color = 8;
  if (textured) {
    const int side = std::max(mesh.texture.width(), mesh.texture.height());
    co.quantization_bits_tex_coord = std::min(30, static_cast<int>(std::ceil(std::log2(side))) + 4);
  }

  draco::GltfEncoder encoder;
  draco::EncoderBuffer buffer;
  const draco::Status s = encoder.EncodeToBuffer(*dm, &buffer);
  if (!s.ok()) return InternalError(fmt::format("EncodeDracoGlb: Draco's glTF encoder failed: {}", s.error_msg_string()));
  return std::vector<uint8_t>(buffer.data(), buffer.data() + buffer.size());
}

Status WriteDracoGlb(const TriangleMesh& mesh, const std::string& path, const GlbOptions& options) {
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<uint8_t> bytes, EncodeDracoGlb(mesh, options));
  return WriteFileAtomically(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace holocap::atlas
