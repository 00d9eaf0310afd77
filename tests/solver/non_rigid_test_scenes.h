// Synthetic problems for the non-rigid solver tests: a closed cylinder, a known smooth bend, a
// brute-force ED graph (the §3 rule, written independently of solver/build_graph.cc so these tests
// do not depend on it), and depth views of a mesh rendered with the simulator's rasteriser.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <numbers>
#include <tuple>
#include <vector>

#include "calib/rig.h"
#include "capture/frame.h"
#include "capture/simulator/rasterizer.h"
#include "core/mesh.h"
#include "core/se3.h"
#include "fusion/deformation_graph.h"

namespace holocap::testing {

// Closed cylinder of `radius_m` about the y axis, y ∈ [−height/2, height/2]: `rows` rings of
// `segments` vertices plus a centre vertex and concentric rings on each cap. Counter-clockwise
// seen from outside; exact normals (caps ±y). Seams between side and caps are separate vertices.
inline TriangleMesh MakeClosedCylinder(float radius_m, float height_m, int rows, int segments, int cap_rings) {
  TriangleMesh m;
  const double pi = std::numbers::pi;
  const float y0 = -0.5f * height_m, y1 = 0.5f * height_m;
  for (int r = 0; r < rows; ++r) {
    const float y = y0 + (y1 - y0) * r / (rows - 1);
    for (int s = 0; s < segments; ++s) {
      const double t = 2 * pi * s / segments;
      const Eigen::Vector3f n(static_cast<float>(std::cos(t)), 0, static_cast<float>(std::sin(t)));
      m.vertices.push_back(Eigen::Vector3f(0, y, 0) + radius_m * n);
      m.normals.push_back(n);
    }
  }
  auto side = [&](int r, int s) { return r * segments + (s % segments); };
  for (int r = 0; r + 1 < rows; ++r)
    for (int s = 0; s < segments; ++s) {
      // Outward normal (cos t, 0, sin t): going up in y and along t.
      m.triangles.emplace_back(side(r, s), side(r + 1, s), side(r + 1, s + 1));
      m.triangles.emplace_back(side(r, s), side(r + 1, s + 1), side(r, s + 1));
    }
  for (int cap = 0; cap < 2; ++cap) {
    const float y = cap == 0 ? y0 : y1;
    const Eigen::Vector3f n(0, cap == 0 ? -1.0f : 1.0f, 0);
    const int centre = static_cast<int>(m.vertices.size());
    m.vertices.push_back(Eigen::Vector3f(0, y, 0));
    m.normals.push_back(n);
    const int first = static_cast<int>(m.vertices.size());
    for (int c = 1; c <= cap_rings; ++c)
      for (int s = 0; s < segments; ++s) {
        const double t = 2 * pi * s / segments;
        const float rr = radius_m * c / cap_rings;
        m.vertices.push_back(Eigen::Vector3f(rr * static_cast<float>(std::cos(t)), y, rr * static_cast<float>(std::sin(t))));
        m.normals.push_back(n);
      }
    auto ring = [&](int c, int s) { return first + (c - 1) * segments + (s % segments); };
    for (int s = 0; s < segments; ++s) {
      if (cap == 1) m.triangles.emplace_back(centre, ring(1, s + 1), ring(1, s));
      else m.triangles.emplace_back(centre, ring(1, s), ring(1, s + 1));
      for (int c = 1; c < cap_rings; ++c) {
        if (cap == 1) {
          m.triangles.emplace_back(ring(c, s), ring(c, s + 1), ring(c + 1, s + 1));
          m.triangles.emplace_back(ring(c, s), ring(c + 1, s + 1), ring(c + 1, s));
        } else {
          m.triangles.emplace_back(ring(c, s), ring(c + 1, s + 1), ring(c, s + 1));
          m.triangles.emplace_back(ring(c, s), ring(c + 1, s), ring(c + 1, s + 1));
        }
      }
    }
  }
  return m;
}

// A smooth bend of the y axis in the x–y plane about y = 0 with curvature κ (rad/m): the point at
// height y and offset x moves onto the arc of radius 1/κ − x, angle κy. y = 0 stays fixed.
struct Bend {
  double kappa = 1.745;  // 30° over 30 cm
  Eigen::Vector3d Point(const Eigen::Vector3d& p) const {
    const double R = 1.0 / kappa - p.x();
    const double a = kappa * p.y();
    return {1.0 / kappa - R * std::cos(a), R * std::sin(a), p.z()};
  }
  // The Jacobian's rotation: the bend rotates by angle κy about +z … applied to normals.
  Eigen::Vector3d Normal(const Eigen::Vector3d& p, const Eigen::Vector3d& n) const {
    return Eigen::AngleAxisd(-kappa * p.y(), Eigen::Vector3d::UnitZ()) * n;
  }
  TriangleMesh Apply(const TriangleMesh& m) const {
    TriangleMesh out = m;
    for (size_t i = 0; i < m.vertices.size(); ++i) {
      out.vertices[i] = Point(m.vertices[i].cast<double>()).cast<float>();
      if (!m.normals.empty()) out.normals[i] = Normal(m.vertices[i].cast<double>(), m.normals[i].cast<double>()).cast<float>();
    }
    return out;
  }
};

// The ED graph by brute force (§3): cubes of `spacing` anchored at the bounding-box minimum; a cube
// with ≥ 5 vertices gives a node at its vertex nearest to the cube's centroid; 8-NN symmetrised;
// each vertex skinned to its 4 nearest nodes within 3σ (σ = spacing/2.5), Gaussian, normalised,
// or to its nearest node alone when none is that close.
inline fusion::DeformationGraph BruteForceGraph(const TriangleMesh& mesh, float spacing) {
  fusion::DeformationGraph g;
  g.node_spacing_m = spacing;
  g.skin_sigma_m = spacing / 2.5f;
  Eigen::Vector3f lo = mesh.vertices[0];
  for (const auto& v : mesh.vertices) lo = lo.cwiseMin(v);
  std::map<std::tuple<int, int, int>, std::vector<int>> cubes;
  for (int i = 0; i < static_cast<int>(mesh.vertices.size()); ++i) {
    const Eigen::Vector3f c = (mesh.vertices[i] - lo) / spacing;
    cubes[{static_cast<int>(c.x()), static_cast<int>(c.y()), static_cast<int>(c.z())}].push_back(i);
  }
  for (const auto& [key, ids] : cubes) {
    if (ids.size() < 5) continue;
    Eigen::Vector3f centroid = Eigen::Vector3f::Zero();
    for (int i : ids) centroid += mesh.vertices[i];
    centroid /= static_cast<float>(ids.size());
    int best = ids[0];
    for (int i : ids)
      if ((mesh.vertices[i] - centroid).squaredNorm() < (mesh.vertices[best] - centroid).squaredNorm()) best = i;
    g.node_positions.push_back(mesh.vertices[best]);
    g.node_normals.push_back(mesh.normals.empty() ? Eigen::Vector3f::UnitY() : mesh.normals[best]);
    g.node_vertex.push_back(best);
  }
  const int n = g.num_nodes();
  std::vector<std::vector<int>> adj(n);
  for (int i = 0; i < n; ++i) {
    std::vector<std::pair<float, int>> d;
    for (int j = 0; j < n; ++j)
      if (j != i) d.emplace_back((g.node_positions[i] - g.node_positions[j]).squaredNorm(), j);
    std::sort(d.begin(), d.end());
    for (int k = 0; k < std::min<int>(fusion::kNodeNeighbours, static_cast<int>(d.size())); ++k) {
      adj[i].push_back(d[k].second);
      adj[d[k].second].push_back(i);
    }
  }
  g.edge_offsets.push_back(0);
  for (int i = 0; i < n; ++i) {
    std::sort(adj[i].begin(), adj[i].end());
    adj[i].erase(std::unique(adj[i].begin(), adj[i].end()), adj[i].end());
    g.edge_targets.insert(g.edge_targets.end(), adj[i].begin(), adj[i].end());
    g.edge_offsets.push_back(static_cast<int>(g.edge_targets.size()));
  }
  const float sigma = g.skin_sigma_m;
  for (const auto& v : mesh.vertices) {
    std::vector<std::pair<float, int>> d;
    for (int k = 0; k < n; ++k) d.emplace_back((v - g.node_positions[k]).squaredNorm(), k);
    std::sort(d.begin(), d.end());
    std::array<int32_t, fusion::kSkinNeighbours> nodes;
    std::array<float, fusion::kSkinNeighbours> weights;
    nodes.fill(-1);
    weights.fill(0.0f);
    float total = 0;
    for (int s = 0; s < std::min<int>(fusion::kSkinNeighbours, n); ++s) {
      if (d[s].first > 9 * sigma * sigma) break;
      nodes[s] = d[s].second;
      weights[s] = std::exp(-d[s].first / (2 * sigma * sigma));
      total += weights[s];
    }
    if (total <= 0) {
      nodes[0] = d[0].second;
      weights[0] = 1;
      total = 1;
    }
    for (float& w : weights) w /= total;
    g.vertex_nodes.push_back(nodes);
    g.vertex_weights.push_back(weights);
  }
  return g;
}

// Camera at `eye` looking at `target` (OpenCV frame: z forward, y down along −up).
inline Transform LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(up).normalized();
  Transform t = Transform::Identity();
  t.linear().col(0) = x;
  t.linear().col(1) = z.cross(x);
  t.linear().col(2) = z;
  t.translation() = eye;
  return t;
}

// A ring of `count` depth cameras around the y axis at `distance_m`, alternately above and below
// the centre, rendering `mesh` exactly (0.1 mm depth counts), as a rig and a frame set.
inline void RenderRing(const TriangleMesh& mesh, int count, double distance_m, int size_px, double fx,
                       calib::Rig* rig, capture::FrameSet* set) {
  rig->sensors.clear();
  set->frames.clear();
  for (int c = 0; c < count; ++c) {
    const double a = 2 * std::numbers::pi * (c + 0.25) / count;
    const Eigen::Vector3d eye(distance_m * std::cos(a), (c % 2 == 0 ? 0.35 : -0.3), distance_m * std::sin(a));
    calib::Sensor sensor;
    sensor.id = "cam" + std::to_string(c);
    sensor.depth = CameraModel::Pinhole(size_px, size_px, fx, fx, (size_px - 1) / 2.0, (size_px - 1) / 2.0);
    sensor.color = sensor.depth;
    sensor.depth_unit_m = 1e-4;
    sensor.min_depth_m = 0.1;
    sensor.max_depth_m = 4.0;
    sensor.world_T_depth = LookAt(eye, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitY());
    const Image<float> depth = capture::RenderDepth(mesh.vertices, mesh.triangles, sensor.depth, sensor.world_T_depth);
    capture::Frame frame;
    frame.sensor_index = c;
    frame.depth.unit_m = 1e-4;
    frame.depth.counts = Image<uint16_t>(size_px, size_px);
    for (int y = 0; y < size_px; ++y)
      for (int x = 0; x < size_px; ++x) {
        const float z = depth.at(x, y);
        if (z > 0 && std::isfinite(z)) frame.depth.counts.at(x, y) = static_cast<uint16_t>(std::lround(z / 1e-4));
      }
    rig->sensors.push_back(sensor);
    set->frames.push_back(std::move(frame));
  }
}

}  // namespace holocap::testing
