// Laplacian eigenmaps (solver/spectral_embedding.h): the shift-invert subspace iteration against
// Eigen's dense SelfAdjointEigenSolver on a small point set; the generalised equation L y = λ D y
// holds for the returned embedding; the sign rule; invariance to a rigid motion; option errors.
#include "solver/spectral_embedding.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <random>

#include "support/test_env.h"

namespace holocap::solver {
namespace {

// Points on a three-axis ellipsoid (distinct axes, so the low eigenvalues are not degenerate).
std::vector<Eigen::Vector3f> EllipsoidPoints(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> g(0.0f, 1.0f);
  std::vector<Eigen::Vector3f> p;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3f u = Eigen::Vector3f(g(rng), g(rng), g(rng)).normalized();
    p.push_back(Eigen::Vector3f(0.9f * u.x(), 0.5f * u.y(), 0.3f * u.z()));
  }
  return p;
}

Eigen::MatrixXd DenseLsym(const Eigen::SparseMatrix<double>& a) {
  const Eigen::MatrixXd ad = Eigen::MatrixXd(a);
  const Eigen::VectorXd d = ad.rowwise().sum();
  const Eigen::VectorXd s = d.cwiseSqrt().cwiseInverse();
  return Eigen::MatrixXd::Identity(a.rows(), a.rows()) - s.asDiagonal() * ad * s.asDiagonal();
}

TEST(SpectralEmbeddingTest, SubspaceIterationMatchesDenseEigensolver) {
  const std::vector<Eigen::Vector3f> pts = EllipsoidPoints(300, 3);
  const Eigen::SparseMatrix<double> a = GaussianKnnAffinity(pts, 10, 1.0f);
  ASSERT_LT((Eigen::MatrixXd(a) - Eigen::MatrixXd(a).transpose()).cwiseAbs().maxCoeff(), 1e-15);
  Eigen::SparseMatrix<double> l = DenseLsym(a).sparseView(1e-300);
  const int count = 9;
  ASSERT_OK_AND_ASSIGN(SymmetricEigenpairs pairs, SmallestEigenpairs(l, count, {.tolerance = 1e-10}));
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> dense(DenseLsym(a));
  ASSERT_EQ(dense.info(), Eigen::Success);
  for (int i = 0; i < count; ++i) {
    EXPECT_NEAR(pairs.values(i), dense.eigenvalues()(i), 1e-9) << "eigenvalue " << i;
    // The gap to the neighbours bounds the eigenvector error (Davis–Kahan): require a real gap.
    const double gap = std::min(i > 0 ? dense.eigenvalues()(i) - dense.eigenvalues()(i - 1) : 1.0,
                                dense.eigenvalues()(i + 1) - dense.eigenvalues()(i));
    if (gap > 1e-4) {
      EXPECT_GT(std::abs(pairs.vectors.col(i).dot(dense.eigenvectors().col(i))), 1.0 - 1e-6) << "eigenvector " << i;
    }
  }
  EXPECT_NEAR(pairs.values(0), 0.0, 1e-9);  // the constant (connected graph)
  EXPECT_GT(dense.eigenvalues()(1), 1e-6);  // connected: a single zero eigenvalue
}

TEST(SpectralEmbeddingTest, EmbeddingSolvesTheGeneralisedProblemWithUnitRmsAndPositiveSkew) {
  const std::vector<Eigen::Vector3f> pts = EllipsoidPoints(400, 5);
  ASSERT_OK_AND_ASSIGN(SpectralEmbedding e, ComputeSpectralEmbedding(pts, {.dimensions = 8}));
  const Eigen::MatrixXd a = Eigen::MatrixXd(GaussianKnnAffinity(pts, 10, 1.0f));
  const Eigen::VectorXd d = a.rowwise().sum();
  const Eigen::MatrixXd lap = Eigen::MatrixXd(d.asDiagonal()) - a;
  ASSERT_EQ(e.coords.rows(), 400);
  ASSERT_EQ(e.coords.cols(), 8);
  for (int c = 0; c < 8; ++c) {
    const Eigen::VectorXd y = e.coords.col(c).cast<double>();
    const Eigen::VectorXd r = lap * y - e.eigenvalues(c) * d.asDiagonal() * y;
    EXPECT_LT(r.norm() / (d.asDiagonal() * y).norm(), 1e-5) << "column " << c;
    EXPECT_NEAR(std::sqrt(y.squaredNorm() / y.size()), 1.0, 1e-5);
    EXPECT_GT(y.array().cube().sum(), 0.0);
    if (c > 0) {
      EXPECT_GE(e.eigenvalues(c), e.eigenvalues(c - 1));
    }
  }
  EXPECT_GT(e.eigenvalues(0), 0.0);
}

TEST(SpectralEmbeddingTest, InvariantToARigidMotion) {
  const std::vector<Eigen::Vector3f> pts = EllipsoidPoints(400, 7);
  const Eigen::Matrix3f r = Eigen::AngleAxisf(0.9f, Eigen::Vector3f(0.3f, 1.0f, -0.2f).normalized()).toRotationMatrix();
  std::vector<Eigen::Vector3f> moved;
  for (const Eigen::Vector3f& p : pts) moved.push_back(r * p + Eigen::Vector3f(0.4f, 1.1f, -0.7f));
  ASSERT_OK_AND_ASSIGN(SpectralEmbedding a, ComputeSpectralEmbedding(pts, {.dimensions = 8}));
  ASSERT_OK_AND_ASSIGN(SpectralEmbedding b, ComputeSpectralEmbedding(moved, {.dimensions = 8}));
  for (int c = 0; c < 8; ++c) {
    EXPECT_NEAR(a.eigenvalues(c), b.eigenvalues(c), 1e-6);
    EXPECT_LT((a.coords.col(c) - b.coords.col(c)).cwiseAbs().maxCoeff(), 1e-3f) << "column " << c;
  }
}

TEST(SpectralEmbeddingTest, BadOptionsAndInputsNameTheField) {
  const std::vector<Eigen::Vector3f> pts = EllipsoidPoints(50, 1);
  Result<SpectralEmbedding> r = ComputeSpectralEmbedding(pts, {.dimensions = 0});
  ASSERT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("dimensions"), std::string::npos);
  r = ComputeSpectralEmbedding(pts, {.neighbours = 1});
  EXPECT_NE(r.status().message().find("neighbours"), std::string::npos);
  r = ComputeSpectralEmbedding(std::span(pts).first(10), {});
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  std::vector<Eigen::Vector3f> bad = pts;
  bad[3].x() = NAN;
  EXPECT_EQ(ComputeSpectralEmbedding(bad, {}).status().code(), StatusCode::kInvalidArgument);
  // Too few iterations to converge: kUnavailable naming the option to raise.
  r = ComputeSpectralEmbedding(pts, {.dimensions = 8, .max_iterations = 1, .tolerance = 1e-14});
  ASSERT_EQ(r.status().code(), StatusCode::kUnavailable);
  EXPECT_NE(r.status().message().find("max_iterations"), std::string::npos);
}

}  // namespace
}  // namespace holocap::solver
