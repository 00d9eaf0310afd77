#include "server/ipc/mesh_message.h"

#include <fmt/format.h>

#include "server/ipc/byte_codec.h"

#include <cstring>

namespace holocap::server::ipc {
namespace {

constexpr char kMagic[4] = {'H', 'C', 'M', 'S'};
constexpr uint32_t kVersion = 1;
constexpr uint32_t kFlagNormals = 1, kFlagColors = 2, kFlagUvs = 4;

}  // namespace

// Offsets: 0 magic "HCMS", 4 version u32, 8 frame_id u64, 16 capture_time_ns u64, 24 points u32,
// 28 faces u32, 32 geometry_bytes u32, 36 texture_bytes u32, 40 flags u32, 44 reserved u32.
std::string EncodeMeshMessage(const MeshMessage& m) {
  std::string out(kMeshMessageHeaderBytes, '\0');
  std::memcpy(out.data(), kMagic, 4);
  StoreLe<uint32_t>(kVersion, out.data() + 4);
  StoreLe<uint64_t>(m.frame_id, out.data() + 8);
  StoreLe<uint64_t>(m.capture_time_ns, out.data() + 16);
  StoreLe<uint32_t>(m.mesh.points, out.data() + 24);
  StoreLe<uint32_t>(m.mesh.faces, out.data() + 28);
  StoreLe<uint32_t>(static_cast<uint32_t>(m.mesh.bytes.size()), out.data() + 32);
  StoreLe<uint32_t>(static_cast<uint32_t>(m.texture.size()), out.data() + 36);
  StoreLe<uint32_t>((m.mesh.has_normals ? kFlagNormals : 0) | (m.mesh.has_colors ? kFlagColors : 0) |
                        (m.mesh.has_uvs ? kFlagUvs : 0),
                    out.data() + 40);
  out += m.mesh.bytes;
  out += m.texture;
  return out;
}

Result<MeshMessage> DecodeMeshMessage(std::string_view in) {
  if (in.size() < kMeshMessageHeaderBytes)
    return DataLossError(fmt::format("mesh message: {} bytes, shorter than the {} byte header", in.size(),
                                     kMeshMessageHeaderBytes));
  if (std::memcmp(in.data(), kMagic, 4) != 0) return DataLossError("mesh message: magic is not 'HCMS'");
  if (const uint32_t v = LoadLe<uint32_t>(in.data() + 4); v != kVersion)
    return DataLossError(fmt::format("mesh message: version {} (this build reads {})", v, kVersion));
  MeshMessage m;
  m.frame_id = LoadLe<uint64_t>(in.data() + 8);
  m.capture_time_ns = LoadLe<uint64_t>(in.data() + 16);
  m.mesh.points = LoadLe<uint32_t>(in.data() + 24);
  m.mesh.faces = LoadLe<uint32_t>(in.data() + 28);
  const uint64_t geometry = LoadLe<uint32_t>(in.data() + 32), texture = LoadLe<uint32_t>(in.data() + 36);
  const uint32_t flags = LoadLe<uint32_t>(in.data() + 40);
  m.mesh.has_normals = flags & kFlagNormals;
  m.mesh.has_colors = flags & kFlagColors;
  m.mesh.has_uvs = flags & kFlagUvs;
  if (kMeshMessageHeaderBytes + geometry + texture != in.size())
    return DataLossError(fmt::format("mesh message: geometry_bytes {} + texture_bytes {} + header {} != {} bytes",
                                     geometry, texture, kMeshMessageHeaderBytes, in.size()));
  m.mesh.bytes.assign(in.substr(kMeshMessageHeaderBytes, geometry));
  m.texture.assign(in.substr(kMeshMessageHeaderBytes + geometry, texture));
  return m;
}

}  // namespace holocap::server::ipc
