// SpectralEmbedding: Laplacian eigenmaps of a point set (algorithm.md §2.5 [lit]), the offline
// targets of the learned correspondence embedding (issue #11). The affinity graph is a symmetrised
// k-nearest-neighbour graph with Gaussian weights A_ij = exp(−d_ij²/(2σ²)) (σ = sigma_scale · the
// mean k-th neighbour distance); L = D − A; the embedding of point i is row i of the eigenvectors
// y of L y = λ D y for the `dimensions` smallest eigenvalues after the first (the constant).
//
// Solver: the generalised problem is solved as the symmetric L_sym = I − D^−½ A D^−½ (z = D^½ y)
// with shift-invert subspace iteration: an Eigen SimplicialLDLT factor of L_sym + s·I (s > 0, so
// it is positive definite), a block of dimensions + 1 + extra vectors, Rayleigh–Ritz every
// iteration, stopping when every wanted Ritz pair has ‖L_sym z − θ z‖ ≤ tolerance. Tested against
// Eigen's dense SelfAdjointEigenSolver (tests/solver/spectral_embedding_test.cc).
//
// Normalisation, sign and order (documented choice, see solver/README.md): columns are in
// increasing eigenvalue order, each scaled to unit RMS over the points, and its sign is fixed so
// that its third moment (skewness) is positive, an intrinsic rule that does not depend on the pose.
// Consistency across the frames of a subject comes from the training tool computing the embedding
// once, on the subject's reference frame, and carrying it to every frame through the shared vertex
// order of the ground-truth meshes (the "tracked reference").
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(SpectralEmbedding e, ComputeSpectralEmbedding(points, {.dimensions = 12}));
//   // e.coords.row(i): point i's embedding; e.eigenvalues(j) of column j.
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <span>

#include "core/status.h"

namespace holocap::solver {

struct SpectralEmbeddingOptions {
  int dimensions = 12;        // k, the eigenvectors kept after the constant one
  int neighbours = 10;        // kNN of the affinity graph
  float sigma_scale = 1.0f;   // σ = sigma_scale · mean distance to the k-th neighbour
  int extra_vectors = 8;      // block size = dimensions + 1 + extra_vectors
  int max_iterations = 400;
  double tolerance = 1e-7;    // residual norm of each wanted eigenpair of L_sym (unit vectors)
  double shift = 1e-3;        // s of the factorised L_sym + s·I
  // kInvalidArgument naming the field.
  Status Validate() const;
};

struct SpectralEmbedding {
  Eigen::MatrixXf coords;        // #points × dimensions
  Eigen::VectorXd eigenvalues;   // dimensions, of L y = λ D y, increasing (the constant's 0 omitted)
  int iterations = 0;
};

// The symmetric Gaussian kNN affinity A (zero diagonal) of `points`.
Eigen::SparseMatrix<double> GaussianKnnAffinity(std::span<const Eigen::Vector3f> points, int neighbours,
                                                float sigma_scale);

// The `count` smallest eigenpairs of a symmetric positive semi-definite sparse matrix, by
// shift-invert subspace iteration (see the file comment). kInvalidArgument for a bad size,
// kUnavailable when it does not converge or the factorisation fails.
struct SymmetricEigenpairs {
  Eigen::VectorXd values;   // increasing
  Eigen::MatrixXd vectors;  // columns, unit
  int iterations = 0;
};
Result<SymmetricEigenpairs> SmallestEigenpairs(const Eigen::SparseMatrix<double>& matrix, int count,
                                               const SpectralEmbeddingOptions& options);

// Laplacian eigenmaps of `points` (≥ dimensions + 2 + neighbours points).
Result<SpectralEmbedding> ComputeSpectralEmbedding(std::span<const Eigen::Vector3f> points,
                                                   const SpectralEmbeddingOptions& options = {});

}  // namespace holocap::solver
