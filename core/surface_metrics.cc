#include "core/surface_metrics.h"

#include <Eigen/Geometry>
#include <tuple>

#include <algorithm>
#include <cmath>

#include "core/mesh_distance.h"
#include "core/mesh_sampling.h"
#include "core/parallel_for.h"

namespace holocap {
namespace {

// Distances from every point to `surface`, split over threads; the closest triangles too when
// `triangles` is given.
std::vector<double> DistancesTo(const MeshDistance& surface, const std::vector<Eigen::Vector3d>& points,
                                std::vector<int>* triangles = nullptr) {
  std::vector<double> out(points.size());
  if (triangles) triangles->assign(points.size(), -1);
  ParallelFor(points.size(), [&](size_t i) {
    const MeshDistance::Closest c = surface.Query(points[i]);
    out[i] = c.distance;
    if (triangles) (*triangles)[i] = c.triangle;
  });
  return out;
}

}  // namespace

Result<SurfaceDistances> ComputeSurfaceDistances(const TriangleMesh& output, const TriangleMesh& ground_truth,
                                                 const SurfaceDistanceOptions& options) {
  Result<MeshSamples> output_samples = SampleMeshSurface(output, {.num_samples = options.num_samples, .seed = options.seed});
  if (!output_samples.ok()) return output_samples.status().WithContext("output mesh");
  Result<MeshSamples> gt_samples =
      SampleMeshSurface(ground_truth, {.num_samples = options.num_samples, .seed = options.seed + 1});
  if (!gt_samples.ok()) return gt_samples.status().WithContext("ground-truth mesh");
  Result<MeshDistance> output_surface = MeshDistance::Build(output);
  if (!output_surface.ok()) return output_surface.status().WithContext("output mesh");
  Result<MeshDistance> gt_surface = MeshDistance::Build(ground_truth);
  if (!gt_surface.ok()) return gt_surface.status().WithContext("ground-truth mesh");
  SurfaceDistances d;
  d.accuracy_m = DistancesTo(*gt_surface, output_samples->points, &d.accuracy_gt_triangle);
  d.completeness_m = DistancesTo(*output_surface, gt_samples->points);
  d.completeness_points = std::move(gt_samples->points);
  d.completeness_gt_triangle = std::move(gt_samples->triangles);
  return d;
}

std::vector<double> TriangleCurvature(const TriangleMesh& mesh) {
  const size_t nf = mesh.triangles.size();
  std::vector<Eigen::Vector3d> normal(nf), centre(nf);
  for (size_t f = 0; f < nf; ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(), b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    normal[f] = (b - a).cross(c - a);
    const double len = normal[f].norm();
    normal[f] = len > 0 ? Eigen::Vector3d(normal[f] / len) : Eigen::Vector3d::Zero();
    centre[f] = (a + b + c) / 3.0;
  }
  // Edges by (min, max) vertex: sort the 3·#F half-edges so the two faces of an edge are adjacent.
  std::vector<std::tuple<int, int, int>> edges;
  edges.reserve(3 * nf);
  for (size_t f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k) {
      const int u = mesh.triangles[f][k], v = mesh.triangles[f][(k + 1) % 3];
      edges.emplace_back(std::min(u, v), std::max(u, v), static_cast<int>(f));
    }
  std::sort(edges.begin(), edges.end());
  std::vector<double> out(nf, 0.0);
  for (size_t i = 0; i < edges.size();) {
    size_t j = i;
    while (j < edges.size() && std::get<0>(edges[j]) == std::get<0>(edges[i]) &&
           std::get<1>(edges[j]) == std::get<1>(edges[i]))
      ++j;
    for (size_t a = i; a < j; ++a)
      for (size_t b = a + 1; b < j; ++b) {
        const int fa = std::get<2>(edges[a]), fb = std::get<2>(edges[b]);
        if (normal[fa].isZero() || normal[fb].isZero()) continue;
        const double dist = (centre[fa] - centre[fb]).norm();
        if (!(dist > 0)) continue;
        const double angle = std::acos(std::clamp(normal[fa].dot(normal[fb]), -1.0, 1.0));
        out[fa] = std::max(out[fa], angle / dist);
        out[fb] = std::max(out[fb], angle / dist);
      }
    i = j;
  }
  return out;
}

SurfaceDistances SelectAccuracy(const SurfaceDistances& distances, const std::vector<bool>& region) {
  SurfaceDistances out;
  for (size_t i = 0; i < distances.accuracy_m.size() && i < distances.accuracy_gt_triangle.size(); ++i) {
    const int t = distances.accuracy_gt_triangle[i];
    if (t >= 0 && static_cast<size_t>(t) < region.size() && region[t]) {
      out.accuracy_m.push_back(distances.accuracy_m[i]);
      out.accuracy_gt_triangle.push_back(t);
    }
  }
  return out;
}

double Quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  const double pos = std::clamp(q, 0.0, 1.0) * static_cast<double>(values.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, values.size() - 1);
  return values[lo] + (pos - static_cast<double>(lo)) * (values[hi] - values[lo]);
}

SurfaceMetrics SummarizeSurfaceDistances(const SurfaceDistances& d) {
  SurfaceMetrics m;
  m.accuracy_samples = static_cast<int64_t>(d.accuracy_m.size());
  m.completeness_samples = static_cast<int64_t>(d.completeness_m.size());
  if (!d.accuracy_m.empty()) {
    double sum = 0, sum2 = 0, max = 0;
    for (double v : d.accuracy_m) {
      sum += v;
      sum2 += v * v;
      max = std::max(max, v);
    }
    const double n = static_cast<double>(d.accuracy_m.size());
    m.accuracy_mean_mm = 1e3 * sum / n;
    m.accuracy_rms_mm = 1e3 * std::sqrt(sum2 / n);
    m.accuracy_max_mm = 1e3 * max;
    m.accuracy_median_mm = 1e3 * Quantile(d.accuracy_m, 0.5);
    m.accuracy_p95_mm = 1e3 * Quantile(d.accuracy_m, 0.95);
    m.accuracy_p999_mm = 1e3 * Quantile(d.accuracy_m, 0.999);
  }
  if (!d.completeness_m.empty()) {
    int64_t within5 = 0, within10 = 0;
    for (double v : d.completeness_m) {
      within5 += v <= 0.005;
      within10 += v <= 0.010;
    }
    m.completeness_5mm = static_cast<double>(within5) / static_cast<double>(d.completeness_m.size());
    m.completeness_10mm = static_cast<double>(within10) / static_cast<double>(d.completeness_m.size());
  }
  return m;
}

}  // namespace holocap
