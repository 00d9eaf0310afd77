#include "server/cli/gltf_export.h"

#include <fmt/format.h>
#include <tiny_gltf.h>

#include <cstring>
#include <sstream>

#include "core/file_io.h"

namespace holocap::server {
namespace {

// Appends `bytes` to the single buffer (4-byte aligned) and adds a view over them.
int AddView(tinygltf::Model* m, const void* data, size_t bytes, int target) {
  std::vector<unsigned char>& buf = m->buffers[0].data;
  while (buf.size() % 4 != 0) buf.push_back(0);
  tinygltf::BufferView view;
  view.buffer = 0;
  view.byteOffset = buf.size();
  view.byteLength = bytes;
  view.target = target;
  const auto* p = static_cast<const unsigned char*>(data);
  buf.insert(buf.end(), p, p + bytes);
  m->bufferViews.push_back(view);
  return static_cast<int>(m->bufferViews.size()) - 1;
}

int AddAccessor(tinygltf::Model* m, int view, int component, int type, size_t count, bool normalized = false) {
  tinygltf::Accessor a;
  a.bufferView = view;
  a.componentType = component;
  a.type = type;
  a.count = count;
  a.normalized = normalized;
  m->accessors.push_back(a);
  return static_cast<int>(m->accessors.size()) - 1;
}

}  // namespace

Status WriteGlb(const TriangleMesh& mesh, const std::string& path) {
  if (mesh.vertices.empty() || mesh.triangles.empty())
    return InvalidArgumentError(fmt::format("{}: cannot write an empty mesh as glTF", path));
  tinygltf::Model m;
  m.asset.version = "2.0";
  m.asset.generator = "holocap";
  m.buffers.resize(1);
  tinygltf::Primitive prim;
  prim.mode = TINYGLTF_MODE_TRIANGLES;

  const int pv = AddView(&m, mesh.vertices.data(), mesh.vertices.size() * sizeof(Eigen::Vector3f),
                         TINYGLTF_TARGET_ARRAY_BUFFER);
  const int pa = AddAccessor(&m, pv, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, mesh.vertices.size());
  Eigen::Vector3f lo = mesh.vertices[0], hi = mesh.vertices[0];
  for (const Eigen::Vector3f& v : mesh.vertices) {
    lo = lo.cwiseMin(v);
    hi = hi.cwiseMax(v);
  }
  m.accessors[pa].minValues = {lo.x(), lo.y(), lo.z()};
  m.accessors[pa].maxValues = {hi.x(), hi.y(), hi.z()};
  prim.attributes["POSITION"] = pa;
  static_assert(sizeof(Eigen::Vector3f) == 12);
  if (mesh.normals.size() == mesh.vertices.size()) {
    const int nv = AddView(&m, mesh.normals.data(), mesh.normals.size() * sizeof(Eigen::Vector3f),
                           TINYGLTF_TARGET_ARRAY_BUFFER);
    prim.attributes["NORMAL"] =
        AddAccessor(&m, nv, TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_TYPE_VEC3, mesh.normals.size());
  }
  if (mesh.colors.size() == mesh.vertices.size()) {
    // COLOR_0 as normalised unsigned bytes; VEC4 keeps every element 4-byte aligned.
    std::vector<uint8_t> rgba(mesh.colors.size() * 4);
    for (size_t i = 0; i < mesh.colors.size(); ++i) {
      rgba[4 * i] = mesh.colors[i].r;
      rgba[4 * i + 1] = mesh.colors[i].g;
      rgba[4 * i + 2] = mesh.colors[i].b;
      rgba[4 * i + 3] = 255;
    }
    const int cv = AddView(&m, rgba.data(), rgba.size(), TINYGLTF_TARGET_ARRAY_BUFFER);
    prim.attributes["COLOR_0"] = AddAccessor(&m, cv, TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE, TINYGLTF_TYPE_VEC4,
                                             mesh.colors.size(), /*normalized=*/true);
  }
  std::vector<uint32_t> indices;
  indices.reserve(mesh.triangles.size() * 3);
  for (const Eigen::Vector3i& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) indices.push_back(static_cast<uint32_t>(t[k]));
  const int iv = AddView(&m, indices.data(), indices.size() * 4, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
  prim.indices = AddAccessor(&m, iv, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, TINYGLTF_TYPE_SCALAR, indices.size());

  tinygltf::Mesh gm;
  gm.primitives.push_back(prim);
  m.meshes.push_back(gm);
  tinygltf::Node node;
  node.mesh = 0;
  m.nodes.push_back(node);
  tinygltf::Scene scene;
  scene.nodes.push_back(0);
  m.scenes.push_back(scene);
  m.defaultScene = 0;

  std::ostringstream out;
  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToStream(&m, out, /*prettyPrint=*/false, /*writeBinary=*/true))
    return DataLossError(fmt::format("{}: tinygltf could not serialise the mesh", path));
  return WriteFileAtomically(path, out.str());
}

}  // namespace holocap::server
