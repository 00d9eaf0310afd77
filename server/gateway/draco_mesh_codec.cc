#include "server/gateway/draco_mesh_codec.h"

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/mesh/mesh.h>
#include <fmt/format.h>

#include <cmath>
#include <memory>

namespace holocap::server {
namespace {

int AddAttribute(draco::GeometryAttribute::Type type, int components, draco::DataType data_type, bool normalized,
                 int bytes, size_t count, draco::Mesh* mesh) {
  draco::GeometryAttribute a;
  a.Init(type, nullptr, components, data_type, normalized, bytes, 0);
  return mesh->AddAttribute(a, /*identity_mapping=*/true, static_cast<uint32_t>(count));
}

}  // namespace

Status DracoOptions::Validate() const {
  if (position_bits < 1 || position_bits > 30)
    return InvalidArgumentError(fmt::format("position_bits {}: use 1…30 (11–14 is usual)", position_bits));
  if (normal_bits < 1 || normal_bits > 30)
    return InvalidArgumentError(fmt::format("normal_bits {}: use 1…30 (8 is usual)", normal_bits));
  if (speed < 0 || speed > 10) return InvalidArgumentError(fmt::format("speed {}: use 0…10 (5 for live)", speed));
  return OkStatus();
}

Result<DracoMesh> EncodeDracoMesh(const TriangleMesh& mesh, const DracoOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  const size_t nv = mesh.vertices.size();
  if (nv == 0 || mesh.triangles.empty())
    return InvalidArgumentError(fmt::format("Draco encode: empty mesh ({} vertices, {} triangles)", nv,
                                            mesh.triangles.size()));
  const bool normals = options.normals && !mesh.normals.empty();
  const bool colors = options.colors && !mesh.colors.empty();
  if (normals && mesh.normals.size() != nv)
    return InvalidArgumentError(fmt::format("Draco encode: {} normals for {} vertices", mesh.normals.size(), nv));
  if (colors && mesh.colors.size() != nv)
    return InvalidArgumentError(fmt::format("Draco encode: {} colors for {} vertices", mesh.colors.size(), nv));

  draco::Mesh dm;
  dm.set_num_points(static_cast<uint32_t>(nv));
  const int pos_id = AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32, false, 12, nv, &dm);
  const int nrm_id =
      normals ? AddAttribute(draco::GeometryAttribute::NORMAL, 3, draco::DT_FLOAT32, false, 12, nv, &dm) : -1;
  const int col_id = colors ? AddAttribute(draco::GeometryAttribute::COLOR, 3, draco::DT_UINT8, true, 3, nv, &dm) : -1;
  for (size_t i = 0; i < nv; ++i) {
    const Eigen::Vector3f& p = mesh.vertices[i];
    if (!p.allFinite()) return InvalidArgumentError(fmt::format("Draco encode: vertex {} is not finite", i));
    dm.attribute(pos_id)->SetAttributeValue(draco::AttributeValueIndex(static_cast<uint32_t>(i)), p.data());
    if (normals) {
      const Eigen::Vector3f& n = mesh.normals[i];
      if (!n.allFinite()) return InvalidArgumentError(fmt::format("Draco encode: normal {} is not finite", i));
      dm.attribute(nrm_id)->SetAttributeValue(draco::AttributeValueIndex(static_cast<uint32_t>(i)), n.data());
    }
    if (colors) {
      const uint8_t c[3] = {mesh.colors[i].r, mesh.colors[i].g, mesh.colors[i].b};
      dm.attribute(col_id)->SetAttributeValue(draco::AttributeValueIndex(static_cast<uint32_t>(i)), c);
    }
  }
  for (size_t f = 0; f < mesh.triangles.size(); ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    draco::Mesh::Face face;
    for (int k = 0; k < 3; ++k) {
      if (t[k] < 0 || static_cast<size_t>(t[k]) >= nv)
        return InvalidArgumentError(
            fmt::format("Draco encode: triangle {} index {} is outside 0…{}", f, t[k], nv - 1));
      face[k] = draco::PointIndex(static_cast<uint32_t>(t[k]));
    }
    dm.AddFace(face);
  }

  draco::Encoder encoder;
  encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, options.position_bits);
  if (normals) encoder.SetAttributeQuantization(draco::GeometryAttribute::NORMAL, options.normal_bits);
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
  return mesh;
}

}  // namespace holocap::server
