#include "core/part_metrics.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "core/mesh_distance.h"
#include "core/parallel_for.h"

namespace holocap {
namespace {

int Find(std::vector<int>& parent, int v) {
  while (parent[v] != v) {
    parent[v] = parent[parent[v]];
    v = parent[v];
  }
  return v;
}

// Per vertex, a dense component id (vertices joined by triangles); `count` receives how many.
std::vector<int> VertexComponents(const TriangleMesh& mesh, int* count) {
  std::vector<int> parent(mesh.vertices.size());
  std::iota(parent.begin(), parent.end(), 0);
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const int a = Find(parent, t[0]);
    for (int c = 1; c < 3; ++c) {
      const int b = Find(parent, t[c]);
      if (a != b) parent[b] = a;
    }
  }
  std::vector<int> id(mesh.vertices.size(), -1), out(mesh.vertices.size());
  int n = 0;
  for (size_t v = 0; v < mesh.vertices.size(); ++v) {
    const int r = Find(parent, static_cast<int>(v));
    if (id[r] < 0) id[r] = n++;
    out[v] = id[r];
  }
  *count = n;
  return out;
}

}  // namespace

std::vector<int> TriangleComponents(const TriangleMesh& mesh, int* count) {
  int vertex_components = 0;
  const std::vector<int> vc = VertexComponents(mesh, &vertex_components);
  // Dense over the components that have triangles (isolated vertices are not counted).
  std::vector<int> id(vertex_components, -1), out(mesh.triangles.size());
  int n = 0;
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const int c = vc[mesh.triangles[t][0]];
    if (id[c] < 0) id[c] = n++;
    out[t] = id[c];
  }
  *count = n;
  return out;
}

Result<PartSeparation> MeasurePartSeparation(const TriangleMesh& output, const TriangleMesh& ground_truth,
                                             const std::vector<Eigen::Vector3d>& samples,
                                             const std::vector<int>& sample_triangles,
                                             const PartSeparationOptions& options) {
  if (output.empty()) return InvalidArgumentError("output mesh: no triangles");
  if (ground_truth.empty()) return InvalidArgumentError("ground-truth mesh: no triangles");
  if (samples.size() != sample_triangles.size())
    return InvalidArgumentError("samples and sample_triangles differ in length");
  PartSeparation result;
  result.sample_part.assign(samples.size(), -1);
  result.contact_triangles.assign(ground_truth.triangles.size(), false);

  int components = 0;
  const std::vector<int> tri_component = TriangleComponents(ground_truth, &components);
  std::vector<double> area(components, 0.0);
  double total = 0;
  for (size_t t = 0; t < ground_truth.triangles.size(); ++t) {
    const Eigen::Vector3i& f = ground_truth.triangles[t];
    const Eigen::Vector3d a = ground_truth.vertices[f[0]].cast<double>(), b = ground_truth.vertices[f[1]].cast<double>(),
                          c = ground_truth.vertices[f[2]].cast<double>();
    const double s = 0.5 * (b - a).cross(c - a).norm();
    area[tri_component[t]] += s;
    total += s;
  }
  std::vector<int> part_of(components, -1);
  for (int c = 0; c < components; ++c)
    if (area[c] >= options.min_part_area_fraction * total) part_of[c] = result.parts++;
  if (result.parts < 2) return result;

  // One distance tree per part.
  std::vector<MeshDistance> part_surface;
  for (int p = 0; p < result.parts; ++p) {
    TriangleMesh m;
    m.vertices = ground_truth.vertices;
    for (size_t t = 0; t < ground_truth.triangles.size(); ++t)
      if (part_of[tri_component[t]] == p) m.triangles.push_back(ground_truth.triangles[t]);
    HOLOCAP_ASSIGN_OR_RETURN(MeshDistance d, MeshDistance::Build(m));
    part_surface.push_back(std::move(d));
  }

  // The gap, from the GT samples (each to the nearest other part).
  std::vector<double> other_distance(samples.size(), std::numeric_limits<double>::infinity());
  for (size_t i = 0; i < samples.size(); ++i) {
    const int t = sample_triangles[i];
    if (t >= 0 && static_cast<size_t>(t) < ground_truth.triangles.size()) result.sample_part[i] = part_of[tri_component[t]];
  }
  ParallelFor(samples.size(), [&](size_t i) {
    const int p = result.sample_part[i];
    if (p < 0) return;
    for (int q = 0; q < result.parts; ++q)
      if (q != p) other_distance[i] = std::min(other_distance[i], part_surface[q].Distance(samples[i]));
  });
  result.gap_m = std::numeric_limits<double>::infinity();
  for (double d : other_distance) result.gap_m = std::min(result.gap_m, d);
  if (!std::isfinite(result.gap_m)) result.gap_m = 0;
  // The contact region; none while the parts are further apart than its radius.
  if (result.gap_m <= options.contact_radius_m) {
    std::vector<char> contact(ground_truth.triangles.size(), 0);
    ParallelFor(ground_truth.triangles.size(), [&](size_t t) {
      const int p = part_of[tri_component[t]];
      if (p < 0) return;
      const Eigen::Vector3i& f = ground_truth.triangles[t];
      const Eigen::Vector3d centroid =
          (ground_truth.vertices[f[0]] + ground_truth.vertices[f[1]] + ground_truth.vertices[f[2]]).cast<double>() / 3.0;
      for (int q = 0; q < result.parts && !contact[t]; ++q)
        if (q != p && part_surface[q].Distance(centroid) <= options.contact_radius_m) contact[t] = 1;
    });
    for (size_t t = 0; t < contact.size(); ++t) result.contact_triangles[t] = contact[t] != 0;
  }
  result.separated = result.gap_m > options.separated_gap_m;
  if (!result.separated) return result;

  // Output components and, per component and part, the vertices within near_m of that part.
  int out_components = 0;
  const std::vector<int> vc = VertexComponents(output, &out_components);
  std::vector<uint32_t> near_mask(output.vertices.size(), 0);  // bit p: within near_m of part p (≤ 32 parts tested)
  ParallelFor(output.vertices.size(), [&](size_t v) {
    const Eigen::Vector3d x = output.vertices[v].cast<double>();
    for (int p = 0; p < std::min(result.parts, 32); ++p)
      if (part_surface[p].Distance(x) <= options.near_m) near_mask[v] |= 1u << p;
  });
  std::vector<int> near(static_cast<size_t>(out_components) * result.parts, 0);
  for (size_t v = 0; v < output.vertices.size(); ++v)
    for (int p = 0; p < std::min(result.parts, 32); ++p)
      if (near_mask[v] & (1u << p)) ++near[static_cast<size_t>(vc[v]) * result.parts + p];
  for (int c = 0; c < out_components; ++c)
    for (int p = 0; p < result.parts; ++p)
      for (int q = p + 1; q < result.parts; ++q) {
        const int both = std::min(near[static_cast<size_t>(c) * result.parts + p], near[static_cast<size_t>(c) * result.parts + q]);
        if (both >= options.min_bridge_vertices && both > result.bridge_vertices) {
          result.bridged = true;
          result.bridge_vertices = both;
        }
      }
  return result;
}

}  // namespace holocap
