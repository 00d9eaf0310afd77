#include "core/winding_number.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/parallel_for.h"

namespace holocap {
namespace {

constexpr int kLeafTriangles = 8;

}  // namespace

WindingNumber::WindingNumber(const TriangleMesh& mesh, double beta) : beta_(beta) {
  vertices_.reserve(mesh.vertices.size());
  for (const Eigen::Vector3f& v : mesh.vertices) vertices_.push_back(v.cast<double>());
  triangles_ = mesh.triangles;
  order_.resize(triangles_.size());
  for (size_t t = 0; t < order_.size(); ++t) order_[t] = static_cast<int>(t);
  nodes_.reserve(2 * triangles_.size() / kLeafTriangles + 2);
  if (!triangles_.empty()) Build(0, static_cast<int>(triangles_.size()));
}

int WindingNumber::Build(int first, int count) {
  const int index = static_cast<int>(nodes_.size());
  nodes_.emplace_back();
  Node node;
  node.first = first;
  node.count = count;
  double area_sum = 0;
  Eigen::Vector3d weighted = Eigen::Vector3d::Zero(), lo = Eigen::Vector3d::Constant(INFINITY),
                  hi = Eigen::Vector3d::Constant(-INFINITY), plain = Eigen::Vector3d::Zero();
  node.area_normal.setZero();
  for (int k = first; k < first + count; ++k) {
    const Eigen::Vector3i& t = triangles_[order_[k]];
    const Eigen::Vector3d &a = vertices_[t[0]], &b = vertices_[t[1]], &c = vertices_[t[2]];
    const Eigen::Vector3d n = 0.5 * (b - a).cross(c - a);
    const Eigen::Vector3d centroid = (a + b + c) / 3.0;
    node.area_normal += n;
    area_sum += n.norm();
    weighted += n.norm() * centroid;
    plain += centroid;
    lo = lo.cwiseMin(centroid);
    hi = hi.cwiseMax(centroid);
  }
  node.center = area_sum > 0 ? Eigen::Vector3d(weighted / area_sum) : Eigen::Vector3d(plain / count);
  for (int k = first; k < first + count; ++k)
    for (int c = 0; c < 3; ++c)
      node.radius = std::max(node.radius, (vertices_[triangles_[order_[k]][c]] - node.center).norm());
  if (count > kLeafTriangles) {
    int axis = 0;
    (hi - lo).maxCoeff(&axis);
    const int half = count / 2;
    std::nth_element(order_.begin() + first, order_.begin() + first + half, order_.begin() + first + count,
                     [&](int s, int t) {
                       const Eigen::Vector3i &u = triangles_[s], &v = triangles_[t];
                       return vertices_[u[0]][axis] + vertices_[u[1]][axis] + vertices_[u[2]][axis] <
                              vertices_[v[0]][axis] + vertices_[v[1]][axis] + vertices_[v[2]][axis];
                     });
    node.left = Build(first, half);
    node.right = Build(first + half, count - half);
  }
  nodes_[index] = node;
  return index;
}

double WindingNumber::Solid(int t, const Eigen::Vector3d& p) const {
  const Eigen::Vector3i& tri = triangles_[t];
  const Eigen::Vector3d a = vertices_[tri[0]] - p, b = vertices_[tri[1]] - p, c = vertices_[tri[2]] - p;
  const double la = a.norm(), lb = b.norm(), lc = c.norm();
  const double det = a.dot(b.cross(c));
  const double den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
  return 2.0 * std::atan2(det, den);
}

double WindingNumber::Exact(const Eigen::Vector3d& p) const {
  double omega = 0;
  for (size_t t = 0; t < triangles_.size(); ++t) omega += Solid(static_cast<int>(t), p);
  return omega / (4.0 * std::numbers::pi);
}

double WindingNumber::At(const Eigen::Vector3d& p) const {
  if (nodes_.empty()) return 0.0;
  double omega = 0;
  int stack[128];
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const Node& node = nodes_[stack[--top]];
    const Eigen::Vector3d d = node.center - p;
    const double dist = d.norm();
    if (dist > beta_ * node.radius && dist > 0) {
      omega += node.area_normal.dot(d) / (dist * dist * dist);  // the cluster as one dipole
    } else if (node.left < 0 || top + 2 > 128) {
      for (int k = node.first; k < node.first + node.count; ++k) omega += Solid(order_[k], p);
    } else {
      stack[top++] = node.left;
      stack[top++] = node.right;
    }
  }
  return omega / (4.0 * std::numbers::pi);
}

std::vector<bool> SurfaceBuried(const TriangleMesh& mesh, const std::vector<Eigen::Vector3d>& points,
                                const std::vector<int>& triangles, double offset_m) {
  std::vector<bool> buried(points.size(), false);
  if (points.size() != triangles.size() || mesh.triangles.empty()) return buried;
  const WindingNumber winding(mesh);
  std::vector<char> out(points.size(), 0);  // vector<bool> is not safe to write from several threads
  ParallelFor(points.size(), [&](size_t i) {
    const int t = triangles[i];
    if (t < 0 || static_cast<size_t>(t) >= mesh.triangles.size()) return;
    const Eigen::Vector3i& tri = mesh.triangles[t];
    const Eigen::Vector3d a = mesh.vertices[tri[0]].cast<double>(), b = mesh.vertices[tri[1]].cast<double>(),
                          c = mesh.vertices[tri[2]].cast<double>();
    const Eigen::Vector3d n = (b - a).cross(c - a);
    if (!(n.norm() > 0)) return;
    out[i] = winding.At(points[i] + offset_m * n.normalized()) > 0.5;
  });
  for (size_t i = 0; i < points.size(); ++i) buried[i] = out[i] != 0;
  return buried;
}

}  // namespace holocap
