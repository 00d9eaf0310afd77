// SparseCholesky: SuiteSparse CHOLMOD (supernodal LLᵀ with AMD ordering) behind a small
// interface: the host backend of the non-rigid solve (algorithm.md §6). The symbolic analysis is
// done once per sparsity pattern; each LM iteration refactorises numerically and solves.
//
// CHOLMOD statuses map as Ceres' internal/ceres/suitesparse.cc maps them: CHOLMOD_NOT_POSDEF is a
// recoverable kFailure (the LM loop raises the damping and retries), CHOLMOD_OUT_OF_MEMORY,
// CHOLMOD_TOO_LARGE, CHOLMOD_INVALID and unknown errors are kFatal.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto chol, SparseCholesky::Create());
//   HOLOCAP_RETURN_IF_ERROR(chol->Analyze(upper));          // once per pattern
//   const CholeskyOutcome f = chol->Factorize(upper);        // per iteration
//   if (f.termination == CholeskyTermination::kSuccess) chol->Solve(rhs, &x);
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <memory>
#include <string>

#include "core/status.h"

namespace holocap::solver {

enum class CholeskyTermination { kSuccess, kFailure, kFatal };

struct CholeskyOutcome {
  CholeskyTermination termination = CholeskyTermination::kSuccess;
  std::string message;  // the CHOLMOD status and what it means; empty on success
};

class SparseCholesky {
 public:
  // kInternal when CHOLMOD cannot start.
  static Result<std::unique_ptr<SparseCholesky>> Create();
  ~SparseCholesky();
  SparseCholesky(const SparseCholesky&) = delete;
  SparseCholesky& operator=(const SparseCholesky&) = delete;

  // Symbolic analysis of `upper` (n×n, compressed columns, upper triangle incl. diagonal, sorted
  // indices: what Eigen::SparseMatrix<double>::triangularView<Upper>() and makeCompressed() give).
  // kInvalidArgument for a non-square or uncompressed matrix; kInternal for a CHOLMOD failure.
  Status Analyze(const Eigen::SparseMatrix<double>& upper);
  // Numeric factorisation of a matrix with the analysed pattern.
  CholeskyOutcome Factorize(const Eigen::SparseMatrix<double>& upper);
  // x = A⁻¹ b with the last successful factorisation.
  CholeskyOutcome Solve(const Eigen::VectorXd& b, Eigen::VectorXd* x);

 private:
  SparseCholesky();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace holocap::solver
