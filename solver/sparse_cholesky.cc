// SparseCholesky: CHOLMOD wrapper. See solver/sparse_cholesky.h.
#include "solver/sparse_cholesky.h"

#include <fmt/format.h>

#include <cholmod.h>

namespace holocap::solver {
namespace {

std::string CholmodStatusText(int status) {
  switch (status) {
    case CHOLMOD_OK: return "CHOLMOD_OK";
    case CHOLMOD_NOT_INSTALLED: return "CHOLMOD_NOT_INSTALLED: a required CHOLMOD module is missing";
    case CHOLMOD_OUT_OF_MEMORY: return "CHOLMOD_OUT_OF_MEMORY";
    case CHOLMOD_TOO_LARGE: return "CHOLMOD_TOO_LARGE: integer overflow in the factor size";
    case CHOLMOD_INVALID: return "CHOLMOD_INVALID: invalid input";
    case CHOLMOD_GPU_PROBLEM: return "CHOLMOD_GPU_PROBLEM";
    case CHOLMOD_NOT_POSDEF: return "CHOLMOD_NOT_POSDEF: the matrix is not positive definite";
    case CHOLMOD_DSMALL: return "CHOLMOD_DSMALL: a tiny diagonal entry (ill-conditioned)";
    default: return fmt::format("CHOLMOD status {}", status);
  }
}

// A non-owning cholmod_sparse view of an Eigen compressed upper-triangular matrix.
cholmod_sparse View(const Eigen::SparseMatrix<double>& a) {
  cholmod_sparse m{};
  m.nrow = static_cast<size_t>(a.rows());
  m.ncol = static_cast<size_t>(a.cols());
  m.nzmax = static_cast<size_t>(a.nonZeros());
  m.p = const_cast<int*>(a.outerIndexPtr());
  m.i = const_cast<int*>(a.innerIndexPtr());
  m.x = const_cast<double*>(a.valuePtr());
  m.stype = 1;  // upper triangle stored
  m.itype = CHOLMOD_INT;
  m.xtype = CHOLMOD_REAL;
  m.dtype = CHOLMOD_DOUBLE;
  m.sorted = 1;
  m.packed = 1;
  return m;
}

}  // namespace

struct SparseCholesky::Impl {
  cholmod_common common{};
  cholmod_factor* factor = nullptr;
  bool started = false;
  int n = 0;
  ~Impl() {
    if (factor != nullptr) cholmod_free_factor(&factor, &common);
    if (started) cholmod_finish(&common);
  }
};

SparseCholesky::SparseCholesky() : impl_(std::make_unique<Impl>()) {}
SparseCholesky::~SparseCholesky() = default;

Result<std::unique_ptr<SparseCholesky>> SparseCholesky::Create() {
  std::unique_ptr<SparseCholesky> s(new SparseCholesky());
  if (!cholmod_start(&s->impl_->common)) return InternalError("SparseCholesky: cholmod_start failed");
  s->impl_->started = true;
  s->impl_->common.print = 0;
  s->impl_->common.supernodal = CHOLMOD_SUPERNODAL;  // always LLᵀ: simplicial LDLᵀ accepts indefinite matrices
  s->impl_->common.quick_return_if_not_posdef = 1;
  return s;
}

Status SparseCholesky::Analyze(const Eigen::SparseMatrix<double>& upper) {
  if (upper.rows() != upper.cols() || upper.rows() == 0 || !upper.isCompressed())
    return InvalidArgumentError(fmt::format("SparseCholesky::Analyze: the matrix must be square, non-empty and "
                                            "compressed (makeCompressed()); got {}x{}", upper.rows(), upper.cols()));
  Impl& im = *impl_;
  if (im.factor != nullptr) cholmod_free_factor(&im.factor, &im.common);
  cholmod_sparse a = View(upper);
  im.factor = cholmod_analyze(&a, &im.common);
  if (im.factor == nullptr || im.common.status < CHOLMOD_OK)
    return InternalError(fmt::format("SparseCholesky::Analyze: cholmod_analyze: {}", CholmodStatusText(im.common.status)));
  im.n = static_cast<int>(upper.rows());
  return OkStatus();
}

CholeskyOutcome SparseCholesky::Factorize(const Eigen::SparseMatrix<double>& upper) {
  Impl& im = *impl_;
  if (im.factor == nullptr || upper.rows() != im.n || !upper.isCompressed())
    return {CholeskyTermination::kFatal, "SparseCholesky::Factorize: call Analyze with this pattern first"};
  cholmod_sparse a = View(upper);
  const int ok = cholmod_factorize(&a, im.factor, &im.common);
  const int status = im.common.status;
  if (status == CHOLMOD_NOT_POSDEF) return {CholeskyTermination::kFailure, CholmodStatusText(status)};
  if (status == CHOLMOD_DSMALL) return {CholeskyTermination::kFailure, CholmodStatusText(status)};
  if (!ok || status < CHOLMOD_OK) return {CholeskyTermination::kFatal, CholmodStatusText(status)};
  if (status > CHOLMOD_OK) return {CholeskyTermination::kFailure, CholmodStatusText(status)};
  return {};
}

CholeskyOutcome SparseCholesky::Solve(const Eigen::VectorXd& b, Eigen::VectorXd* x) {
  Impl& im = *impl_;
  if (im.factor == nullptr || b.size() != im.n || x == nullptr)
    return {CholeskyTermination::kFatal, "SparseCholesky::Solve: no factorisation, or b has the wrong size"};
  cholmod_dense rhs{};
  rhs.nrow = static_cast<size_t>(b.size());
  rhs.ncol = 1;
  rhs.nzmax = rhs.nrow;
  rhs.d = rhs.nrow;
  rhs.x = const_cast<double*>(b.data());
  rhs.xtype = CHOLMOD_REAL;
  rhs.dtype = CHOLMOD_DOUBLE;
  cholmod_dense* sol = cholmod_solve(CHOLMOD_A, im.factor, &rhs, &im.common);
  if (sol == nullptr || im.common.status < CHOLMOD_OK) {
    if (sol != nullptr) cholmod_free_dense(&sol, &im.common);
    return {CholeskyTermination::kFatal, fmt::format("cholmod_solve: {}", CholmodStatusText(im.common.status))};
  }
  *x = Eigen::Map<const Eigen::VectorXd>(static_cast<const double*>(sol->x), b.size());
  cholmod_free_dense(&sol, &im.common);
  return {};
}

}  // namespace holocap::solver
