#include "core/mesh_distance.h"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <limits>
#include <unsupported/Eigen/BVH>

namespace holocap {

Eigen::Vector3d ClosestPointOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                       const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;  // vertex region A
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;  // vertex region B
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + (d1 / (d1 - d3)) * ab;  // edge region AB
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;  // vertex region C
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + (d2 / (d2 - d6)) * ac;  // edge region AC
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b);  // edge region BC
  const double denom = va + vb + vc;
  if (!(std::abs(denom) > 0)) {
    // Degenerate (collinear) triangle that fell through every region test: take the best edge.
    auto on_segment = [&](const Eigen::Vector3d& s, const Eigen::Vector3d& e) {
      const Eigen::Vector3d d = e - s;
      const double len2 = d.squaredNorm();
      const double t = len2 > 0 ? std::clamp((p - s).dot(d) / len2, 0.0, 1.0) : 0.0;
      return Eigen::Vector3d(s + t * d);
    };
    Eigen::Vector3d best = on_segment(a, b);
    for (const Eigen::Vector3d& q : {on_segment(b, c), on_segment(c, a)})
      if ((q - p).squaredNorm() < (best - p).squaredNorm()) best = q;
    return best;
  }
  const double v = vb / denom, w = vc / denom;
  return a + ab * v + ac * w;  // face region
}

struct MeshDistance::Tree {
  using Box = Eigen::AlignedBox<double, 3>;
  std::vector<Eigen::Vector3d> a, b, c;  // triangle corners, #F each
  Eigen::KdBVH<double, 3, int> bvh;
};

namespace {

// BVMinimize's minimiser: squared distances, remembering the best triangle.
struct ClosestTriangleMinimizer {
  using Scalar = double;
  const std::vector<Eigen::Vector3d>& a;
  const std::vector<Eigen::Vector3d>& b;
  const std::vector<Eigen::Vector3d>& c;
  Eigen::Vector3d p;
  double best_d2 = std::numeric_limits<double>::infinity();
  Eigen::Vector3d best_point = Eigen::Vector3d::Zero();
  int best_triangle = -1;

  double minimumOnVolume(const Eigen::AlignedBox<double, 3>& box) const { return box.squaredExteriorDistance(p); }
  double minimumOnObject(int f) {
    const Eigen::Vector3d q = ClosestPointOnTriangle(p, a[f], b[f], c[f]);
    const double d2 = (q - p).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      best_point = q;
      best_triangle = f;
    }
    return d2;
  }
};

}  // namespace

Result<MeshDistance> MeshDistance::Build(const TriangleMesh& mesh) {
  if (mesh.triangles.empty()) return InvalidArgumentError("mesh distance: the mesh has no triangles");
  auto tree = std::make_unique<Tree>();
  const size_t nf = mesh.triangles.size();
  const int nv = static_cast<int>(mesh.vertices.size());
  tree->a.resize(nf);
  tree->b.resize(nf);
  tree->c.resize(nf);
  std::vector<int> ids(nf);
  std::vector<Tree::Box> boxes(nf);
  for (size_t f = 0; f < nf; ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    for (int k = 0; k < 3; ++k)
      if (t[k] < 0 || t[k] >= nv)
        return InvalidArgumentError(
            fmt::format("mesh distance: triangle {} has vertex index {} out of range [0, {})", f, t[k], nv));
    tree->a[f] = mesh.vertices[t[0]].cast<double>();
    tree->b[f] = mesh.vertices[t[1]].cast<double>();
    tree->c[f] = mesh.vertices[t[2]].cast<double>();
    boxes[f] = Tree::Box(tree->a[f]);
    boxes[f].extend(tree->b[f]);
    boxes[f].extend(tree->c[f]);
    ids[f] = static_cast<int>(f);
  }
  tree->bvh.init(ids.begin(), ids.end(), boxes.begin(), boxes.end());
  return MeshDistance(std::move(tree));
}

MeshDistance::MeshDistance(std::unique_ptr<Tree> tree) : tree_(std::move(tree)) {}
MeshDistance::MeshDistance(MeshDistance&&) noexcept = default;
MeshDistance& MeshDistance::operator=(MeshDistance&&) noexcept = default;
MeshDistance::~MeshDistance() = default;

size_t MeshDistance::num_triangles() const { return tree_->a.size(); }

MeshDistance::Closest MeshDistance::Query(const Eigen::Vector3d& p) const {
  ClosestTriangleMinimizer minimizer{tree_->a, tree_->b, tree_->c, p};
  Eigen::BVMinimize(tree_->bvh, minimizer);
  return Closest{std::sqrt(minimizer.best_d2), minimizer.best_point, minimizer.best_triangle};
}

}  // namespace holocap
