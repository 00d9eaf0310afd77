// SimplifyMesh: see simplify_mesh.h.
#include "atlas/simplify_mesh.h"

#include <Eigen/Geometry>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Tools/Decimater/DecimaterT.hh>
#include <OpenMesh/Tools/Decimater/ModNormalFlippingT.hh>
#include <OpenMesh/Tools/Decimater/ModQuadricT.hh>
#include <fmt/format.h>

#include <vector>

namespace holocap::atlas {
namespace {

struct Traits : public OpenMesh::DefaultTraits {
  VertexAttributes(OpenMesh::Attributes::Status | OpenMesh::Attributes::Color);
  EdgeAttributes(OpenMesh::Attributes::Status);
  HalfedgeAttributes(OpenMesh::Attributes::Status | OpenMesh::Attributes::PrevHalfedge);
  FaceAttributes(OpenMesh::Attributes::Status | OpenMesh::Attributes::Normal);
  typedef OpenMesh::Vec3uc Color;
};
using OmMesh = OpenMesh::TriMesh_ArrayKernelT<Traits>;

}  // namespace

Status SimplifyMesh(int64_t max_triangles, TriangleMesh* mesh, SimplifyReport* report) {
  if (mesh == nullptr) return InvalidArgumentError("SimplifyMesh: `mesh` is null");
  if (max_triangles < 4)
    return InvalidArgumentError(fmt::format("max_triangles = {}: must be at least 4 (0 disables simplification)",
                                            max_triangles));
  SimplifyReport r;
  r.input_triangles = static_cast<int64_t>(mesh->triangles.size());
  if (r.input_triangles <= max_triangles) {
    r.output_triangles = r.input_triangles;
    if (report != nullptr) *report = r;
    return OkStatus();
  }
  const bool colors = mesh->colors.size() == mesh->vertices.size();
  OmMesh om;
  std::vector<OmMesh::VertexHandle> vh(mesh->vertices.size());
  for (size_t i = 0; i < mesh->vertices.size(); ++i) {
    const Eigen::Vector3f& p = mesh->vertices[i];
    vh[i] = om.add_vertex(OmMesh::Point(p.x(), p.y(), p.z()));
    if (colors) om.set_color(vh[i], OmMesh::Color(mesh->colors[i].r, mesh->colors[i].g, mesh->colors[i].b));
  }
  for (const Eigen::Vector3i& t : mesh->triangles) {
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || !om.add_face(vh[t[0]], vh[t[1]], vh[t[2]]).is_valid())
      ++r.dropped_non_manifold;
  }
  om.update_face_normals();
  {
    OpenMesh::Decimater::DecimaterT<OmMesh> decimater(om);
    OpenMesh::Decimater::ModQuadricT<OmMesh>::Handle quadric;
    OpenMesh::Decimater::ModNormalFlippingT<OmMesh>::Handle flipping;
    decimater.add(quadric);
    decimater.add(flipping);
    decimater.module(quadric).unset_max_err();
    if (!decimater.initialize()) return InternalError("SimplifyMesh: OpenMesh's decimater did not initialise");
    decimater.decimate_to_faces(0, static_cast<size_t>(max_triangles));
  }
  om.garbage_collection();

  TriangleMesh out;
  out.vertices.resize(om.n_vertices());
  if (colors) out.colors.resize(om.n_vertices());
  for (const OmMesh::VertexHandle v : om.vertices()) {
    const OmMesh::Point& p = om.point(v);
    out.vertices[v.idx()] = Eigen::Vector3f(p[0], p[1], p[2]);
    if (colors) {
      const OmMesh::Color& c = om.color(v);
      out.colors[v.idx()] = Rgb8{c[0], c[1], c[2]};
    }
  }
  out.triangles.reserve(om.n_faces());
  out.normals.assign(out.vertices.size(), Eigen::Vector3f::Zero());
  for (const OmMesh::FaceHandle f : om.faces()) {
    Eigen::Vector3i t;
    int k = 0;
    for (const OmMesh::VertexHandle v : om.fv_range(f)) t[k++] = v.idx();
    out.triangles.push_back(t);
    const Eigen::Vector3f n = (out.vertices[t[1]] - out.vertices[t[0]]).cross(out.vertices[t[2]] - out.vertices[t[0]]);
    for (int c = 0; c < 3; ++c) out.normals[t[c]] += n;  // area-weighted
  }
  for (Eigen::Vector3f& n : out.normals) {
    const float len = n.norm();
    n = len > 0 ? Eigen::Vector3f(n / len) : Eigen::Vector3f(0, 0, 1);
  }
  r.output_triangles = static_cast<int64_t>(out.triangles.size());
  *mesh = std::move(out);
  if (report != nullptr) *report = r;
  return OkStatus();
}

int64_t DropCollapsedTriangles(TriangleMesh* mesh) {
  const bool uvs = mesh->corner_uvs.size() == 3 * mesh->triangles.size();
  size_t kept = 0;
  for (size_t f = 0; f < mesh->triangles.size(); ++f) {
    const Eigen::Vector3i& t = mesh->triangles[f];
    const Eigen::Vector3f &a = mesh->vertices[t[0]], &b = mesh->vertices[t[1]], &c = mesh->vertices[t[2]];
    if (a == b || b == c || a == c) continue;
    if (kept != f) {
      mesh->triangles[kept] = t;
      if (uvs)
        for (int k = 0; k < 3; ++k) mesh->corner_uvs[3 * kept + k] = mesh->corner_uvs[3 * f + k];
    }
    ++kept;
  }
  const int64_t removed = static_cast<int64_t>(mesh->triangles.size() - kept);
  mesh->triangles.resize(kept);
  if (uvs) mesh->corner_uvs.resize(3 * kept);
  return removed;
}

}  // namespace holocap::atlas
