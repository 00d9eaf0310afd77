// Laplacian eigenmaps by shift-invert subspace iteration. See solver/spectral_embedding.h.
#include "solver/spectral_embedding.h"

#include <fmt/format.h>

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <cmath>
#include <vector>

#include "solver/learned_point_grid.h"

namespace holocap::solver {

Status SpectralEmbeddingOptions::Validate() const {
  if (dimensions < 1 || dimensions > 64)
    return InvalidArgumentError(fmt::format("SpectralEmbeddingOptions.dimensions = {}: must be in [1, 64]", dimensions));
  if (neighbours < 2 || neighbours > 64)
    return InvalidArgumentError(fmt::format("SpectralEmbeddingOptions.neighbours = {}: must be in [2, 64]", neighbours));
  if (!(sigma_scale > 0) || !std::isfinite(sigma_scale))
    return InvalidArgumentError(fmt::format("SpectralEmbeddingOptions.sigma_scale = {}: must be positive", sigma_scale));
  if (extra_vectors < 0 || extra_vectors > 64)
    return InvalidArgumentError(fmt::format("SpectralEmbeddingOptions.extra_vectors = {}: must be in [0, 64]", extra_vectors));
  if (max_iterations < 1)
    return InvalidArgumentError(fmt::format("SpectralEmbeddingOptions.max_iterations = {}: must be >= 1", max_iterations));
  if (!(tolerance > 0))
    return InvalidArgumentError(fmt::format("SpectralEmbeddingOptions.tolerance = {}: must be positive", tolerance));
  if (!(shift > 0) || !std::isfinite(shift))
    return InvalidArgumentError(fmt::format("SpectralEmbeddingOptions.shift = {}: must be positive (L_sym + s·I must "
                                            "be positive definite)", shift));
  return OkStatus();
}

Eigen::SparseMatrix<double> GaussianKnnAffinity(std::span<const Eigen::Vector3f> points, int neighbours,
                                                float sigma_scale) {
  const int n = static_cast<int>(points.size());
  Eigen::SparseMatrix<double> a(n, n);
  if (n < 2) return a;
  // Cell size from the bounding box and the count (about one point per cell on a surface).
  Eigen::AlignedBox3f box;
  for (const Eigen::Vector3f& p : points) box.extend(p);
  const float cell = std::max(1e-4f, box.diagonal().norm() / std::sqrt(static_cast<float>(n)));
  const LearnedPointGrid grid(points, cell);
  std::vector<std::vector<int>> knn(n);
  double kth_sum = 0;
  for (int i = 0; i < n; ++i) {
    grid.Nearest(points[i], neighbours + 1, &knn[i]);  // includes i itself
    kth_sum += (points[knn[i].back()] - points[i]).norm();
  }
  const double sigma = std::max(1e-9, sigma_scale * kth_sum / n);
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<size_t>(2 * n * neighbours));
  for (int i = 0; i < n; ++i)
    for (int j : knn[i]) {
      if (j == i) continue;
      const double w = std::exp(-(points[i] - points[j]).squaredNorm() / (2 * sigma * sigma));
      t.emplace_back(i, j, w);
      t.emplace_back(j, i, w);
    }
  // Symmetrised by max: a pair found from both sides appears twice per direction.
  a.setFromTriplets(t.begin(), t.end(), [](double x, double y) { return std::max(x, y); });
  return a;
}

Result<SymmetricEigenpairs> SmallestEigenpairs(const Eigen::SparseMatrix<double>& matrix, int count,
                                               const SpectralEmbeddingOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  const int n = static_cast<int>(matrix.rows());
  if (matrix.cols() != n || count < 1 || count > n)
    return InvalidArgumentError(fmt::format("SmallestEigenpairs: a {}×{} matrix and count {}: need a square matrix and "
                                            "1 <= count <= rows", matrix.rows(), matrix.cols(), count));
  const int block = std::min(n, count + options.extra_vectors);
  Eigen::SparseMatrix<double> shifted = matrix;
  for (int i = 0; i < n; ++i) shifted.coeffRef(i, i) += options.shift;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(shifted);
  if (ldlt.info() != Eigen::Success)
    return UnavailableError("SmallestEigenpairs: the LDLᵀ factorisation of matrix + shift·I failed (not positive "
                            "definite? raise SpectralEmbeddingOptions.shift)");
  // Deterministic start: a fixed pseudo-random block (no seed dependence in the result beyond sign).
  Eigen::MatrixXd x(n, block);
  uint64_t state = 0x9E3779B97F4A7C15ull;
  for (int c = 0; c < block; ++c)
    for (int r = 0; r < n; ++r) {
      state = state * 6364136223846793005ull + 1442695040888963407ull;
      x(r, c) = static_cast<double>(state >> 11) / 9007199254740992.0 - 0.5;
    }
  SymmetricEigenpairs out;
  Eigen::MatrixXd q;
  for (int it = 1; it <= options.max_iterations; ++it) {
    q = Eigen::HouseholderQR<Eigen::MatrixXd>(x).householderQ() * Eigen::MatrixXd::Identity(n, block);
    // Rayleigh–Ritz on span(q).
    const Eigen::MatrixXd aq = matrix * q;
    const Eigen::MatrixXd t = q.transpose() * aq;
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> small(0.5 * (t + t.transpose()));
    q = q * small.eigenvectors();  // increasing Ritz values
    const Eigen::MatrixXd r = matrix * q - q * small.eigenvalues().asDiagonal();
    double worst = 0;
    for (int c = 0; c < count; ++c) worst = std::max(worst, r.col(c).norm());
    out.iterations = it;
    if (worst <= options.tolerance) {
      out.values = small.eigenvalues().head(count);
      out.vectors = q.leftCols(count);
      return out;
    }
    x = ldlt.solve(q);
    if (ldlt.info() != Eigen::Success) return UnavailableError("SmallestEigenpairs: the shift-invert solve failed");
  }
  return UnavailableError(fmt::format("SmallestEigenpairs: {} eigenpairs did not converge to {} in {} iterations "
                                      "(raise SpectralEmbeddingOptions.max_iterations or extra_vectors)",
                                      count, options.tolerance, options.max_iterations));
}

Result<SpectralEmbedding> ComputeSpectralEmbedding(std::span<const Eigen::Vector3f> points,
                                                   const SpectralEmbeddingOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  const int n = static_cast<int>(points.size());
  if (n < options.dimensions + options.neighbours + 2)
    return InvalidArgumentError(fmt::format("ComputeSpectralEmbedding: {} points, need at least dimensions + "
                                            "neighbours + 2 = {}", n, options.dimensions + options.neighbours + 2));
  for (const Eigen::Vector3f& p : points)
    if (!p.allFinite()) return InvalidArgumentError("ComputeSpectralEmbedding: a point is not finite");
  const Eigen::SparseMatrix<double> a = GaussianKnnAffinity(points, options.neighbours, options.sigma_scale);
  Eigen::VectorXd d = Eigen::VectorXd::Zero(n);
  for (int k = 0; k < a.outerSize(); ++k)
    for (Eigen::SparseMatrix<double>::InnerIterator it(a, k); it; ++it) d(it.row()) += it.value();
  const Eigen::VectorXd d_isqrt = d.cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  // L_sym = I − D^−½ A D^−½.
  Eigen::SparseMatrix<double> l = -(d_isqrt.asDiagonal() * a * d_isqrt.asDiagonal());
  Eigen::SparseMatrix<double> identity(n, n);
  identity.setIdentity();
  l += identity;
  l.makeCompressed();
  HOLOCAP_ASSIGN_OR_RETURN(SymmetricEigenpairs pairs, SmallestEigenpairs(l, options.dimensions + 1, options));
  SpectralEmbedding e;
  e.iterations = pairs.iterations;
  e.eigenvalues = pairs.values.tail(options.dimensions);
  e.coords.resize(n, options.dimensions);
  for (int c = 0; c < options.dimensions; ++c) {
    Eigen::VectorXd y = d_isqrt.cwiseProduct(pairs.vectors.col(c + 1));  // y = D^−½ z
    y /= std::max(1e-300, std::sqrt(y.squaredNorm() / n));                 // unit RMS
    if (y.array().cube().sum() < 0) y = -y;                                // positive skewness
    e.coords.col(c) = y.cast<float>();
  }
  return e;
}

}  // namespace holocap::solver
