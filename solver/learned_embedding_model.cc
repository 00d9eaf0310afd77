// Ridge-regression embedding models and their file format. See solver/learned_embedding_model.h.
#include "solver/learned_embedding_model.h"

#include <fmt/format.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <vector>

namespace holocap::solver {
namespace {

constexpr char kMagic[8] = {'H', 'O', 'L', 'O', 'C', 'O', 'R', 'R'};

uint64_t Fnv1a(const std::string& bytes) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

class Writer {
 public:
  template <class T>
  void Put(const T& v) {
    bytes.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void PutFloats(const float* p, size_t n) { bytes.append(reinterpret_cast<const char*>(p), n * sizeof(float)); }
  std::string bytes;
};

class Reader {
 public:
  explicit Reader(const std::string& b) : bytes_(b) {}
  template <class T>
  bool Get(T* v) {
    if (at_ + sizeof(T) > bytes_.size()) return false;
    std::memcpy(v, bytes_.data() + at_, sizeof(T));
    at_ += sizeof(T);
    return true;
  }
  bool GetFloats(float* p, size_t n) {
    if (at_ + n * sizeof(float) > bytes_.size()) return false;
    std::memcpy(p, bytes_.data() + at_, n * sizeof(float));
    at_ += n * sizeof(float);
    return true;
  }
  size_t at() const { return at_; }

 private:
  const std::string& bytes_;
  size_t at_ = 0;
};

// Row-major copy helpers (the file stores matrices row by row).
std::vector<float> RowMajor(const Eigen::MatrixXf& m) {
  std::vector<float> v(static_cast<size_t>(m.size()));
  Eigen::Map<Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(v.data(), m.rows(), m.cols()) = m;
  return v;
}

}  // namespace

Status LearnedFitOptions::Validate() const {
  if (kind != LearnedModelKind::kLinear && kind != LearnedModelKind::kFourier)
    return InvalidArgumentError("LearnedFitOptions.kind: linear or fourier");
  if (fourier_features < 1 || fourier_features > 8192)
    return InvalidArgumentError(fmt::format("LearnedFitOptions.fourier_features = {}: must be in [1, 8192]", fourier_features));
  if (!(bandwidth > 0) || !std::isfinite(bandwidth))
    return InvalidArgumentError(fmt::format("LearnedFitOptions.bandwidth = {}: must be positive", bandwidth));
  if (!(ridge >= 0) || !std::isfinite(ridge))
    return InvalidArgumentError(fmt::format("LearnedFitOptions.ridge = {}: must be >= 0", ridge));
  return OkStatus();
}

void LearnedEmbeddingModel::Lift(const Eigen::MatrixXf& x, Eigen::MatrixXf* lifted) const {
  const Eigen::Index n = x.rows();
  const Eigen::MatrixXf xs = (x.rowwise() - mean.transpose()).array().rowwise() * inv_std.transpose().array();
  lifted->resize(n, lifted_dim() + 1);
  if (kind == LearnedModelKind::kFourier) {
    const float scale = std::sqrt(2.0f / static_cast<float>(omega.rows()));
    lifted->leftCols(lifted_dim()) =
        ((xs * omega.transpose()).rowwise() + phase.transpose()).array().cos() * scale;
  } else {
    lifted->leftCols(lifted_dim()) = xs;
  }
  lifted->col(lifted_dim()).setOnes();
}

void LearnedEmbeddingModel::Evaluate(const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const {
  Eigen::MatrixXf lifted;
  Lift(x, &lifted);
  if (!(descriptor_weight > 0)) {
    *y = lifted * weights.transpose();
    return;
  }
  y->resize(x.rows(), match_dim());
  y->leftCols(output_dim()) = lifted * weights.transpose();
  y->rightCols(input_dim()) =
      ((x.rowwise() - mean.transpose()).array().rowwise() * inv_std.transpose().array()) * descriptor_weight;
}

Status LearnedEmbeddingModel::Validate() const {
  HOLOCAP_RETURN_IF_ERROR(features.Validate());
  if (kind != LearnedModelKind::kLinear && kind != LearnedModelKind::kFourier)
    return InvalidArgumentError(fmt::format("LearnedEmbeddingModel.kind = {}: 1 (linear) or 2 (fourier)",
                                            static_cast<uint32_t>(kind)));
  if (input_dim() != FeatureDimension(features) || inv_std.size() != input_dim())
    return InvalidArgumentError(fmt::format("LearnedEmbeddingModel: input_dim {} (inv_std {}) but the feature options "
                                            "give {}", input_dim(), inv_std.size(), FeatureDimension(features)));
  if (kind == LearnedModelKind::kFourier && (omega.cols() != input_dim() || phase.size() != omega.rows() || omega.rows() < 1))
    return InvalidArgumentError("LearnedEmbeddingModel: omega must be D × input_dim and phase D");
  if (output_dim() < 1 || weights.cols() != lifted_dim() + 1)
    return InvalidArgumentError(fmt::format("LearnedEmbeddingModel.weights: {}×{}, need output_dim × {}", weights.rows(),
                                            weights.cols(), lifted_dim() + 1));
  if (!mean.allFinite() || !inv_std.allFinite() || !omega.allFinite() || !phase.allFinite() || !weights.allFinite())
    return InvalidArgumentError("LearnedEmbeddingModel: a value is not finite");
  return OkStatus();
}

Result<LearnedEmbeddingModel> FitLearnedEmbeddingModel(const Eigen::MatrixXf& x, const Eigen::MatrixXf& y,
                                                       const LearnedFeatureOptions& features,
                                                       const LearnedFitOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  HOLOCAP_RETURN_IF_ERROR(features.Validate());
  if (x.rows() != y.rows() || x.rows() < 2 || x.cols() != FeatureDimension(features) || y.cols() < 1)
    return InvalidArgumentError(fmt::format("FitLearnedEmbeddingModel: x {}×{}, y {}×{}: need the same row count (≥ 2), "
                                            "{} feature columns and ≥ 1 target", x.rows(), x.cols(), y.rows(), y.cols(),
                                            FeatureDimension(features)));
  LearnedEmbeddingModel m;
  m.kind = options.kind;
  m.features = features;
  const double n = static_cast<double>(x.rows());
  m.mean = x.colwise().mean().transpose();
  const Eigen::VectorXf var = ((x.rowwise() - m.mean.transpose()).array().square().colwise().sum() / n).transpose();
  m.inv_std = (var.array() + 1e-8f).rsqrt().matrix();
  if (options.kind == LearnedModelKind::kFourier) {
    std::mt19937_64 rng(options.seed);
    std::normal_distribution<float> normal(0.0f, 1.0f / options.bandwidth);
    std::uniform_real_distribution<float> uniform(0.0f, 2.0f * static_cast<float>(M_PI));
    m.omega.resize(options.fourier_features, x.cols());
    for (Eigen::Index r = 0; r < m.omega.rows(); ++r)
      for (Eigen::Index c = 0; c < m.omega.cols(); ++c) m.omega(r, c) = normal(rng);
    m.phase.resize(options.fourier_features);
    for (Eigen::Index r = 0; r < m.phase.size(); ++r) m.phase(r) = uniform(rng);
  }
  m.weights.setZero(y.cols(), m.lifted_dim() + 1);  // sizes for Lift
  m.ridge = options.ridge;
  return RefitLearnedEmbeddingOutput(m, x, y, options.ridge);
}

Result<LearnedEmbeddingModel> RefitLearnedEmbeddingOutput(const LearnedEmbeddingModel& basis, const Eigen::MatrixXf& x,
                                                          const Eigen::MatrixXf& y, float ridge) {
  if (x.rows() != y.rows() || x.rows() < 2 || x.cols() != basis.input_dim() || y.cols() < 1 || !(ridge >= 0))
    return InvalidArgumentError(fmt::format("RefitLearnedEmbeddingOutput: x {}×{}, y {}×{}, ridge {}: need the same row "
                                            "count (≥ 2), {} feature columns, ≥ 1 target and ridge ≥ 0", x.rows(),
                                            x.cols(), y.rows(), y.cols(), ridge, basis.input_dim()));
  LearnedEmbeddingModel m = basis;
  const double n = static_cast<double>(x.rows());
  Eigen::MatrixXf lifted;
  m.Lift(x, &lifted);
  const Eigen::MatrixXd z = lifted.cast<double>();
  Eigen::MatrixXd normal = z.transpose() * z;
  normal.diagonal().head(m.lifted_dim()).array() += ridge * n;  // the bias is not shrunk
  normal.diagonal()(m.lifted_dim()) += 1e-9 * n;
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(normal);
  if (ldlt.info() != Eigen::Success) return UnavailableError("RefitLearnedEmbeddingOutput: the normal equations are singular");
  m.weights = ldlt.solve(z.transpose() * y.cast<double>()).transpose().cast<float>();
  HOLOCAP_RETURN_IF_ERROR(m.Validate());
  return m;
}

Status SaveLearnedEmbeddingModel(const LearnedEmbeddingModel& m, const std::string& path) {
  HOLOCAP_RETURN_IF_ERROR(m.Validate());
  Writer w;
  w.bytes.append(kMagic, sizeof(kMagic));
  w.Put(LearnedEmbeddingModel::kFormatVersion);
  w.Put(static_cast<uint32_t>(m.kind));
  w.Put(m.features.voxel_m);
  w.Put(m.features.radius_m);
  w.Put(static_cast<int32_t>(m.features.shells));
  w.Put(static_cast<int32_t>(m.features.bins));
  w.Put(static_cast<int32_t>(m.input_dim()));
  w.Put(static_cast<int32_t>(m.output_dim()));
  w.Put(static_cast<int32_t>(m.lifted_dim()));
  w.Put(static_cast<uint32_t>(m.fit_on_key ? 1 : 0));
  w.Put(m.ridge);
  w.Put(m.descriptor_weight);
  w.PutFloats(m.mean.data(), m.mean.size());
  w.PutFloats(m.inv_std.data(), m.inv_std.size());
  if (m.kind == LearnedModelKind::kFourier) {
    const std::vector<float> omega = RowMajor(m.omega);
    w.PutFloats(omega.data(), omega.size());
    w.PutFloats(m.phase.data(), m.phase.size());
  }
  const std::vector<float> weights = RowMajor(m.weights);
  w.PutFloats(weights.data(), weights.size());
  w.Put(Fnv1a(w.bytes));
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) return NotFoundError(fmt::format("{}: cannot open the model file for writing (does the folder exist?)", path));
  f.write(w.bytes.data(), static_cast<std::streamsize>(w.bytes.size()));
  if (!f) return DataLossError(fmt::format("{}: writing the model failed (disk full?)", path));
  return OkStatus();
}

Result<LearnedEmbeddingModel> LoadLearnedEmbeddingModel(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f)
    return NotFoundError(fmt::format("{}: no correspondence model there (train one with `holocap train "
                                     "correspondences --out {}`)", path, path));
  const std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  auto bad = [&](const std::string& why) {
    return DataLossError(fmt::format("{}: not a usable holocap correspondence model: {} (retrain it with `holocap train "
                                     "correspondences --out {}`)", path, why, path));
  };
  if (bytes.size() < sizeof(kMagic) + sizeof(uint64_t) || std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0)
    return bad("missing the HOLOCORR magic");
  const std::string body = bytes.substr(0, bytes.size() - sizeof(uint64_t));
  Reader r(body);
  char magic[8];
  for (char& c : magic) r.Get(&c);
  uint32_t version = 0, kind = 0;
  int32_t shells = 0, bins = 0, in = 0, out = 0, lifted = 0;
  LearnedEmbeddingModel m;
  if (!r.Get(&version)) return bad("truncated header");
  if (version != LearnedEmbeddingModel::kFormatVersion)
    return bad(fmt::format("format version {}, this build reads version {}", version, LearnedEmbeddingModel::kFormatVersion));
  if (!r.Get(&kind) || !r.Get(&m.features.voxel_m) || !r.Get(&m.features.radius_m) || !r.Get(&shells) ||
      !r.Get(&bins) || !r.Get(&in) || !r.Get(&out) || !r.Get(&lifted))
    return bad("truncated header");
  uint32_t fit_on_key = 0;
  if (!r.Get(&fit_on_key) || !r.Get(&m.ridge) || !r.Get(&m.descriptor_weight)) return bad("truncated header");
  if (fit_on_key > 1 || !(m.ridge >= 0) || !(m.descriptor_weight >= 0))
    return bad("bad fit_on_key, ridge or descriptor_weight");
  m.fit_on_key = fit_on_key == 1;
  if (kind != 1 && kind != 2) return bad(fmt::format("unknown model kind {}", kind));
  if (in < 1 || in > 4096 || out < 1 || out > 256 || lifted < 1 || lifted > 8192) return bad("implausible sizes");
  m.kind = static_cast<LearnedModelKind>(kind);
  m.features.shells = shells;
  m.features.bins = bins;
  m.mean.resize(in);
  m.inv_std.resize(in);
  bool ok = r.GetFloats(m.mean.data(), in) && r.GetFloats(m.inv_std.data(), in);
  if (ok && m.kind == LearnedModelKind::kFourier) {
    std::vector<float> omega(static_cast<size_t>(lifted) * in);
    m.phase.resize(lifted);
    ok = r.GetFloats(omega.data(), omega.size()) && r.GetFloats(m.phase.data(), lifted);
    if (ok) m.omega = Eigen::Map<Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(omega.data(), lifted, in);
  }
  std::vector<float> weights(static_cast<size_t>(out) * (lifted + 1));
  ok = ok && r.GetFloats(weights.data(), weights.size());
  if (!ok) return bad("truncated arrays");
  if (r.at() != body.size()) return bad(fmt::format("{} unexpected trailing bytes", body.size() - r.at()));
  uint64_t stored = 0;
  std::memcpy(&stored, bytes.data() + body.size(), sizeof(stored));
  if (stored != Fnv1a(body)) return bad("checksum mismatch (corrupted file)");
  m.weights = Eigen::Map<Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(weights.data(), out, lifted + 1);
  if (Status s = m.Validate(); !s.ok()) return bad(s.message());
  return m;
}

}  // namespace holocap::solver
