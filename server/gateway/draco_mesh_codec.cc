#include "server/gateway/draco_mesh_codec.h"

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/mesh/mesh.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

namespace holocap::server {
namespace {

int AddAttribute(draco::GeometryAttribute::Type type, int components, draco::DataType data_type, bool normalized,
                 int bytes, size_t count, draco::Mesh* mesh) {
  draco::GeometryAttribute a;
  a.Init(type, nullptr, components, data_type, normalized, bytes, 0);
  return mesh->AddAttribute(a, /*identity_mapping=*/true, static_cast<uint32_t>(count));
}

// options.uv_bits, or from the texture size: 1/16 texel steps (under 1/32 texel error).
int UvBits(const TriangleMesh& mesh, const DracoOptions& options) {
  if (options.uv_bits > 0) return options.uv_bits;
  const int side = std::max(mesh.texture.width(), mesh.texture.height());
  if (side <= 0) return 12;
  return std::min(30, static_cast<int>(std::ceil(std::log2(static_cast<double>(side)))) + 4);
}

}  // namespace

Status DracoOptions::Validate() const {
  if (position_bits < 1 || position_bits > 30)
    return InvalidArgumentError(fmt::format("position_bits {}: use 1…30 (11–14 is usual)", position_bits));
  if (normal_bits < 1 || normal_bits > 30)
    return InvalidArgumentError(fmt::format("normal_bits {}: use 1…30 (8 is usual)", normal_bits));
  if (uv_bits < 0 || uv_bits > 30)
    return InvalidArgumentError(fmt::format("uv_bits {}: use 0 (from the texture size) or 1…30", uv_bits));
  if (speed < 0 || speed > 10) return InvalidArgumentError(fmt::format("speed {}: use 0…10 (5 for live)", speed));
  return OkStatus();
}

Result<DracoMesh> EncodeDracoMesh(const TriangleMesh& mesh, const DracoOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  const size_t nv = mesh.vertices.size(), nf = mesh.triangles.size();
  if (nv == 0 || nf == 0)
    return InvalidArgumentError(fmt::format("Draco encode: empty mesh ({} vertices, {} triangles)", nv, nf));
  const bool uvs = options.uvs && !mesh.corner_uvs.empty();
  const bool normals = options.normals && !mesh.normals.empty();
  const bool colors = options.colors && !mesh.colors.empty() && !uvs;  // the atlas replaces vertex colour
  if (normals && mesh.normals.size() != nv)
    return InvalidArgumentError(fmt::format("Draco encode: {} normals for {} vertices", mesh.normals.size(), nv));
  if (colors && mesh.colors.size() != nv)
    return InvalidArgumentError(fmt::format("Draco encode: {} colors for {} vertices", mesh.colors.size(), nv));
  if (uvs && mesh.corner_uvs.size() != 3 * nf)
    return InvalidArgumentError(fmt::format("Draco encode: {} corner_uvs for {} triangles (3 per triangle)",
                                            mesh.corner_uvs.size(), nf));
  for (size_t i = 0; i < nv; ++i) {
    if (!mesh.vertices[i].allFinite()) return InvalidArgumentError(fmt::format("Draco encode: vertex {} is not finite", i));
    if (normals && !mesh.normals[i].allFinite())
      return InvalidArgumentError(fmt::format("Draco encode: normal {} is not finite", i));
  }
  for (size_t f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k) {
      const int v = mesh.triangles[f][k];
      if (v < 0 || static_cast<size_t>(v) >= nv)
        return InvalidArgumentError(fmt::format("Draco encode: triangle {} index {} is outside 0…{}", f, v, nv - 1));
      if (uvs && !mesh.corner_uvs[3 * f + k].allFinite())
        return InvalidArgumentError(fmt::format("Draco encode: corner_uvs[{}] (triangle {}) is not finite", 3 * f + k, f));
    }

  // Points: the vertices, or with UVs one per distinct (vertex, uv) pair (a seam splits a vertex).
  std::vector<uint32_t> point_vertex;      // point → input vertex
  std::vector<Eigen::Vector2f> point_uv;   // point → uv (with UVs)
  std::vector<uint32_t> corner_point(3 * nf);
  if (uvs) {
    // Each vertex chains its points (head → next); a corner reuses the point with the same uv.
    std::vector<int64_t> head(nv, -1), next;
    next.reserve(3 * nf);
    point_vertex.reserve(3 * nf);
    point_uv.reserve(3 * nf);
    for (size_t c = 0; c < 3 * nf; ++c) {
      const int v = mesh.triangles[c / 3][static_cast<int>(c % 3)];
      const Eigen::Vector2f& uv = mesh.corner_uvs[c];
      int64_t p = head[v];
      while (p >= 0 && (point_uv[p].x() != uv.x() || point_uv[p].y() != uv.y())) p = next[p];
      if (p < 0) {
        p = static_cast<int64_t>(point_vertex.size());
        point_vertex.push_back(static_cast<uint32_t>(v));
        point_uv.push_back(uv);
        next.push_back(head[v]);
        head[v] = p;
      }
      corner_point[c] = static_cast<uint32_t>(p);
    }
  } else {
    point_vertex.resize(nv);
    for (size_t i = 0; i < nv; ++i) point_vertex[i] = static_cast<uint32_t>(i);
    for (size_t c = 0; c < 3 * nf; ++c) corner_point[c] = static_cast<uint32_t>(mesh.triangles[c / 3][static_cast<int>(c % 3)]);
  }
  const size_t np = point_vertex.size();

  draco::Mesh dm;
  dm.set_num_points(static_cast<uint32_t>(np));
  const int pos_id = AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32, false, 12, np, &dm);
  const int nrm_id =
      normals ? AddAttribute(draco::GeometryAttribute::NORMAL, 3, draco::DT_FLOAT32, false, 12, np, &dm) : -1;
  const int col_id = colors ? AddAttribute(draco::GeometryAttribute::COLOR, 3, draco::DT_UINT8, true, 3, np, &dm) : -1;
  const int uv_id = uvs ? AddAttribute(draco::GeometryAttribute::TEX_COORD, 2, draco::DT_FLOAT32, false, 8, np, &dm) : -1;
  for (size_t p = 0; p < np; ++p) {
    const draco::AttributeValueIndex a(static_cast<uint32_t>(p));
    const uint32_t i = point_vertex[p];
    dm.attribute(pos_id)->SetAttributeValue(a, mesh.vertices[i].data());
    if (normals) dm.attribute(nrm_id)->SetAttributeValue(a, mesh.normals[i].data());
    if (colors) {
      const uint8_t c[3] = {mesh.colors[i].r, mesh.colors[i].g, mesh.colors[i].b};
      dm.attribute(col_id)->SetAttributeValue(a, c);
    }
    if (uvs) dm.attribute(uv_id)->SetAttributeValue(a, point_uv[p].data());
  }
  for (size_t f = 0; f < nf; ++f) {
    draco::Mesh::Face face;
    for (int k = 0; k < 3; ++k) face[k] = draco::PointIndex(corner_point[3 * f + k]);
    dm.AddFace(face);
  }

  draco::Encoder encoder;
  encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, options.position_bits);
  if (normals) encoder.SetAttributeQuantization(draco::GeometryAttribute::NORMAL, options.normal_bits);
  if (uvs) encoder.SetAttributeQuantization(draco::GeometryAttribute::TEX_COORD, UvBits(mesh, options));
  encoder.SetSpeedOptions(options.speed, options.speed);
  encoder.SetTrackEncodedProperties(true);
  draco::EncoderBuffer buffer;
  if (const draco::Status s = encoder.EncodeMeshToBuffer(dm, &buffer); !s.ok())
    return InternalError(fmt::format("Draco encode failed: {}", s.error_msg_string()));
  DracoMesh out;
  out.bytes.assign(buffer.data(), buffer.size());
  out.points = static_cast<uint32_t>(encoder.num_encoded_points());
  out.faces = static_cast<uint32_t>(encoder.num_encoded_faces());
  out.has_normals = normals;
  out.has_colors = colors;
  out.has_uvs = uvs;
  return out;
}

Result<TriangleMesh> DecodeDracoMesh(std::string_view bytes) {
  draco::DecoderBuffer buffer;
  buffer.Init(bytes.data(), bytes.size());
  const draco::StatusOr<draco::EncodedGeometryType> type = draco::Decoder::GetEncodedGeometryType(&buffer);
  if (!type.ok()) return InvalidArgumentError(fmt::format("Draco decode: {}", type.status().error_msg_string()));
  if (type.value() != draco::TRIANGULAR_MESH)
    return InvalidArgumentError("Draco decode: not a triangle mesh (a point cloud?)");
  draco::Decoder decoder;
  draco::StatusOr<std::unique_ptr<draco::Mesh>> decoded = decoder.DecodeMeshFromBuffer(&buffer);
  if (!decoded.ok()) return InvalidArgumentError(fmt::format("Draco decode: {}", decoded.status().error_msg_string()));
  const std::unique_ptr<draco::Mesh> dm = std::move(decoded).value();
  const draco::PointAttribute* pos = dm->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  if (pos == nullptr) return InvalidArgumentError("Draco decode: the mesh has no POSITION attribute");
  const draco::PointAttribute* nrm = dm->GetNamedAttribute(draco::GeometryAttribute::NORMAL);
  const draco::PointAttribute* col = dm->GetNamedAttribute(draco::GeometryAttribute::COLOR);
  const draco::PointAttribute* uv = dm->GetNamedAttribute(draco::GeometryAttribute::TEX_COORD);

  TriangleMesh mesh;
  const uint32_t n = dm->num_points();
  mesh.vertices.resize(n);
  if (nrm) mesh.normals.resize(n);
  if (col) mesh.colors.resize(n);
  for (draco::PointIndex i(0); i < n; ++i) {
    float p[3] = {0, 0, 0};
    pos->ConvertValue<float, 3>(pos->mapped_index(i), p);
    mesh.vertices[i.value()] = Eigen::Vector3f(p[0], p[1], p[2]);
    if (nrm) {
      float v[3] = {0, 0, 0};
      nrm->ConvertValue<float, 3>(nrm->mapped_index(i), v);
      mesh.normals[i.value()] = Eigen::Vector3f(v[0], v[1], v[2]);
    }
    if (col) {
      uint8_t c[3] = {0, 0, 0};
      col->ConvertValue<uint8_t, 3>(col->mapped_index(i), c);
      mesh.colors[i.value()] = {c[0], c[1], c[2]};
    }
  }
  mesh.triangles.resize(dm->num_faces());
  for (draco::FaceIndex f(0); f < dm->num_faces(); ++f) {
    const draco::Mesh::Face& face = dm->face(f);
    mesh.triangles[f.value()] = Eigen::Vector3i(static_cast<int>(face[0].value()), static_cast<int>(face[1].value()),
                                                static_cast<int>(face[2].value()));
  }
  if (uv) {
    mesh.corner_uvs.resize(3 * static_cast<size_t>(dm->num_faces()));
    for (draco::FaceIndex f(0); f < dm->num_faces(); ++f)
      for (int k = 0; k < 3; ++k) {
        float t[2] = {0, 0};
        uv->ConvertValue<float, 2>(uv->mapped_index(dm->face(f)[k]), t);
        mesh.corner_uvs[3 * static_cast<size_t>(f.value()) + k] = Eigen::Vector2f(t[0], t[1]);
      }
  }
  return mesh;
}

}  // namespace holocap::server
