#include "server/process/mesh_playlist.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <filesystem>

#include "core/mesh_manifest.h"
#include "core/ply_io.h"

namespace holocap::server {

TriangleMesh SampleMesh(int f, int count) {
  constexpr int kSlices = 48, kStacks = 24;
  constexpr double kPi = 3.14159265358979323846;
  const double phase = 2 * kPi * f / count;
  TriangleMesh m;
  auto add = [&](double theta, double phi) {
    const double r = 0.5 * (1 + 0.12 * std::sin(4 * theta + phase) * std::sin(phi));
    const Eigen::Vector3f n(static_cast<float>(std::sin(phi) * std::cos(theta)), static_cast<float>(std::cos(phi)),
                            static_cast<float>(std::sin(phi) * std::sin(theta)));
    m.vertices.push_back(Eigen::Vector3f(0, 1, 0) + static_cast<float>(r) * n);
    m.normals.push_back(n);
    m.colors.push_back({static_cast<uint8_t>(127.5f * (n.x() + 1)), static_cast<uint8_t>(127.5f * (n.y() + 1)),
                        static_cast<uint8_t>(127.5f * (n.z() + 1))});
  };
  add(0, 0);  // north pole: vertex 0
  for (int s = 1; s < kStacks; ++s)
    for (int l = 0; l < kSlices; ++l) add(2 * kPi * l / kSlices, kPi * s / kStacks);
  add(0, kPi);  // south pole
  const int south = static_cast<int>(m.vertices.size()) - 1;
  auto ring = [&](int s, int l) { return 1 + (s - 1) * kSlices + (l % kSlices); };
  for (int l = 0; l < kSlices; ++l) m.triangles.emplace_back(0, ring(1, l + 1), ring(1, l));
  for (int s = 1; s + 1 < kStacks; ++s)
    for (int l = 0; l < kSlices; ++l) {
      m.triangles.emplace_back(ring(s, l), ring(s, l + 1), ring(s + 1, l));
      m.triangles.emplace_back(ring(s, l + 1), ring(s + 1, l + 1), ring(s + 1, l));
    }
  for (int l = 0; l < kSlices; ++l) m.triangles.emplace_back(south, ring(kStacks - 1, l), ring(kStacks - 1, l + 1));
  return m;
}

Result<MeshPlaylist> LoadMeshPlaylist(const std::string& meshes, const DracoOptions& draco, bool keep_sources) {
  MeshPlaylist list;
  auto encode = [&](TriangleMesh mesh, const std::string& what) -> Status {
    if (keep_sources) {  // the producer encodes as it publishes
      list.sources.push_back(std::move(mesh));
      return OkStatus();
    }
    const auto t0 = std::chrono::steady_clock::now();
    Result<DracoMesh> drc = EncodeDracoMesh(mesh, draco);
    if (!drc.ok()) return drc.status().WithContext(what);
    list.encode_seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    list.meshes.push_back(std::move(drc).value());
    return OkStatus();
  };
  if (meshes.empty()) {
    constexpr int kSampleFrames = 60;
    for (int f = 0; f < kSampleFrames; ++f)
      HOLOCAP_RETURN_IF_ERROR(encode(SampleMesh(f, kSampleFrames), fmt::format("sample mesh {}", f)));
    list.fps = 30;
    list.sample = true;
    return list;
  }
  std::filesystem::path manifest_path = meshes;
  if (std::filesystem::is_directory(manifest_path)) manifest_path /= "manifest.json";
  Result<MeshManifest> manifest = ReadMeshManifest(manifest_path.string());
  if (!manifest.ok()) return manifest.status().WithContext("--meshes");
  if (manifest->frames.empty())
    return InvalidArgumentError(fmt::format("--meshes {}: the manifest lists no frames", manifest_path.string()));
  list.fps = manifest->fps;
  const std::filesystem::path dir = manifest_path.parent_path();
  for (const MeshManifestFrame& f : manifest->frames) {
    const std::string file = (dir / f.file).string();
    Result<TriangleMesh> mesh = ReadPly(file);
    if (!mesh.ok()) return mesh.status().WithContext(fmt::format("--meshes: frame {}", f.frame));
    HOLOCAP_RETURN_IF_ERROR(encode(std::move(*mesh), fmt::format("--meshes: frame {} ({})", f.frame, file)));
  }
  spdlog::info("{} {} meshes from {}", keep_sources ? "loaded" : "encoded", list.size(), manifest_path.string());
  return list;
}

}  // namespace holocap::server
