#include "server/ipc/mesh_message.h"

#include <fmt/format.h>

#include <cstring>

namespace holocap::server::ipc {
namespace {

constexpr char kMagic[4] = {'H', 'C', 'M', 'S'};
constexpr uint32_t kVersion = 1;
constexpr uint32_t kFlagNormals = 1, kFlagColors = 2, kFlagUvs = 4;

template <class T>
void Put(std::string* out, size_t offset, T v) {
  for (size_t i = 0; i < sizeof(T); ++i) (*out)[offset + i] = static_cast<char>((static_cast<uint64_t>(v) >> (8 * i)) & 0xff);
}
template <class T>
T Get(std::string_view in, size_t offset) {
  uint64_t v = 0;
  for (size_t i = 0; i < sizeof(T); ++i) v |= static_cast<uint64_t>(static_cast<uint8_t>(in[offset + i])) << (8 * i);
  return static_cast<T>(v);
}

}  // namespace

// Offsets: 0 magic "HCMS", 4 version u32, 8 frame_id u64, 16 capture_time_ns u64, 24 points u32,
// 28 faces u32, 32 geometry_bytes u32, 36 texture_bytes u32, 40 flags u32, 44 reserved u32.
std::string EncodeMeshMessage(const MeshMessage& m) {
  std::string out(kMeshMessageHeaderBytes, '\0');
  std::memcpy(out.data(), kMagic, 4);
  Put<uint32_t>(&out, 4, kVersion);
  Put<uint64_t>(&out, 8, m.frame_id);
  Put<uint64_t>(&out, 16, m.capture_time_ns);
  Put<uint32_t>(&out, 24, m.mesh.points);
  Put<uint32_t>(&out, 28, m.mesh.faces);
  Put<uint32_t>(&out, 32, static_cast<uint32_t>(m.mesh.bytes.size()));
  Put<uint32_t>(&out, 36, static_cast<uint32_t>(m.texture.size()));
  Put<uint32_t>(&out, 40, (m.mesh.has_normals ? kFlagNormals : 0) | (m.mesh.has_colors ? kFlagColors : 0) |
                                (m.mesh.has_uvs ? kFlagUvs : 0));
  out += m.mesh.bytes;
  out += m.texture;
  return out;
}

Result<MeshMessage> DecodeMeshMessage(std::string_view in) {
  if (in.size() < kMeshMessageHeaderBytes)
    return DataLossError(fmt::format("mesh message: {} bytes, shorter than the {} byte header", in.size(),
                                     kMeshMessageHeaderBytes));
  if (std::memcmp(in.data(), kMagic, 4) != 0) return DataLossError("mesh message: magic is not 'HCMS'");
  if (const uint32_t v = Get<uint32_t>(in, 4); v != kVersion)
    return DataLossError(fmt::format("mesh message: version {} (this build reads {})", v, kVersion));
  MeshMessage m;
  m.frame_id = Get<uint64_t>(in, 8);
  m.capture_time_ns = Get<uint64_t>(in, 16);
  m.mesh.points = Get<uint32_t>(in, 24);
  m.mesh.faces = Get<uint32_t>(in, 28);
  const uint64_t geometry = Get<uint32_t>(in, 32), texture = Get<uint32_t>(in, 36);
  const uint32_t flags = Get<uint32_t>(in, 40);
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
