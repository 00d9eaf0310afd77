// The learned spectral-embedding correspondence source. See solver/learned_correspondence_source.h.
#include "solver/learned_correspondence_source.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <mutex>

#include "core/parallel_for.h"
#include "solver/learned_embedding_device.h"
#include "solver/learned_point_grid.h"
#include "solver/spectral_embedding.h"

#ifndef HOLOCAP_SOURCE_DIR
#define HOLOCAP_SOURCE_DIR ""
#endif

namespace holocap::solver {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

class LearnedSource final : public CorrespondenceSource {
 public:
  LearnedSource(LearnedEmbeddingModel model, const LearnedMatchOptions& options)
      : model_(std::move(model)), options_(options) {}
  std::string_view name() const override { return "learned"; }

  Status Find(const CorrespondenceQuery& q, Correspondences* out) const override {
    HOLOCAP_RETURN_IF_ERROR(CheckCorrespondenceQuery(q, out));
    out->clear();
    const std::shared_ptr<const KeyState> state = KeySamples(q);
    const EmbeddedSamples& key = state->samples;
    const fusion::DeformationGraph& g = *q.graph;
    std::vector<Eigen::Vector3f> kp(key.samples.points.size()), kn(key.samples.points.size());
    for (size_t i = 0; i < kp.size(); ++i) {
      const int v = key.samples.source[i];
      kp[i] = fusion::WarpPoint(g, *q.predicted, g.vertex_nodes[v], g.vertex_weights[v], q.key_vertices[v]);
      kn[i] = fusion::WarpNormal(*q.predicted, g.vertex_nodes[v], g.vertex_weights[v], q.key_normals[v]);
    }
    HOLOCAP_ASSIGN_OR_RETURN(const std::shared_ptr<const DataState> data_state, DataSamples(state, *q.data, q.registry));
    const EmbeddedSamples& data = data_state->samples;
    std::vector<LearnedMatch> matches;
    MatchEmbeddings(kp, kn, key.embedding, data.samples.points, data.samples.normals, data.embedding, options_, &matches);
    for (const LearnedMatch& m : matches)
      out->push_back({key.samples.source[m.key], data.samples.points[m.data], std::max(0.05f, 1.0f - m.ratio)});
    return OkStatus();
  }

 private:
  struct KeyState {
    EmbeddedSamples samples;
    LearnedEmbeddingModel model;  // model_, refitted to this key when fit_on_key
  };
  // The key surface's samples and embedding, recomputed when the key vertices change. Shared, so a
  // concurrent call with another key cannot change what a running Find reads.
  std::shared_ptr<const KeyState> KeySamples(const CorrespondenceQuery& q) const {
    std::lock_guard<std::mutex> lock(mutex_);
    const bool same = cached_data_ == q.key_vertices.data() && cached_size_ == q.key_vertices.size() &&
                      !q.key_vertices.empty() && cached_first_ == q.key_vertices.front() &&
                      cached_last_ == q.key_vertices.back();
    if (!same || key_ == nullptr) {
      auto state = std::make_shared<KeyState>();
      state->samples = EmbedKeySurface(model_, q.key_vertices, q.key_normals, &state->model);
      key_ = std::move(state);
      cached_data_ = q.key_vertices.data();
      cached_size_ = q.key_vertices.size();
      if (!q.key_vertices.empty()) {
        cached_first_ = q.key_vertices.front();
        cached_last_ = q.key_vertices.back();
      }
    }
    return key_;
  }

  // The data side's samples and embedding, which depend only on the data cloud and the key's model:
  // TrackNonRigid re-queries the source before every forward iteration with the same cloud and a
  // new predicted warp, so all but the first query of a frame reuse them. Keyed by the cloud's
  // content (FNV-1a over its points and normals), not its address, and by the key state.
  struct DataState {
    std::shared_ptr<const KeyState> key;  // held, so a later key state cannot reuse its address
    uint64_t hash = 0;
    size_t size = 0;
    bool device = false;
    EmbeddedSamples samples;
  };
  // With a registry the descriptors and embedding run on the device (EmbedSamplesOnDevice: the same
  // arithmetic as the host's to float rounding), the voxel resampling on the host.
  Result<std::shared_ptr<const DataState>> DataSamples(const std::shared_ptr<const KeyState>& key, const DataCloud& cloud,
                                                       cl::ProgramRegistry* registry) const {
    const uint64_t hash = ContentHash(cloud);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (data_ != nullptr && data_->key == key && data_->hash == hash && data_->size == cloud.points.size() &&
          data_->device == (registry != nullptr))
        return std::shared_ptr<const DataState>(data_);
    }
    auto state = std::make_shared<DataState>();
    state->key = key;
    state->hash = hash;
    state->size = cloud.points.size();
    state->device = registry != nullptr;
    if (registry != nullptr) {
      state->samples.samples = VoxelSample(cloud.points, cloud.normals, key->model.features.voxel_m);
      HOLOCAP_RETURN_IF_ERROR(
          EmbedSamplesOnDevice(*registry, key->model, state->samples.samples, nullptr, &state->samples.embedding));
    } else {
      state->samples = EmbedSurface(key->model, cloud.points, cloud.normals);
    }
    std::lock_guard<std::mutex> lock(mutex_);
    data_ = state;
    return std::shared_ptr<const DataState>(state);
  }
  static uint64_t ContentHash(const DataCloud& cloud) {
    uint64_t h = 1469598103934665603ull;
    auto mix = [&h](const void* bytes, size_t n) {
      const unsigned char* p = static_cast<const unsigned char*>(bytes);
      for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
    };
    mix(cloud.points.data(), cloud.points.size() * sizeof(Eigen::Vector3f));
    mix(cloud.normals.data(), cloud.normals.size() * sizeof(Eigen::Vector3f));
    return h;
  }

  LearnedEmbeddingModel model_;
  LearnedMatchOptions options_;
  mutable std::mutex mutex_;
  mutable std::shared_ptr<const KeyState> key_;
  mutable std::shared_ptr<const DataState> data_;
  mutable const Eigen::Vector3f* cached_data_ = nullptr;
  mutable size_t cached_size_ = 0;
  mutable Eigen::Vector3f cached_first_ = Eigen::Vector3f::Zero(), cached_last_ = Eigen::Vector3f::Zero();
};

}  // namespace

Status LearnedMatchOptions::Validate() const {
  if (!(gate_m > 0) || !std::isfinite(gate_m))
    return InvalidArgumentError(fmt::format("LearnedMatchOptions.gate_m = {}: must be a positive length in metres", gate_m));
  if (!(normal_gate >= -1.0f && normal_gate <= 1.0f))
    return InvalidArgumentError(fmt::format("LearnedMatchOptions.normal_gate = {}: a cosine in [-1, 1]", normal_gate));
  if (!(ratio > 0.0f && ratio <= 1.0f))
    return InvalidArgumentError(fmt::format("LearnedMatchOptions.ratio = {}: must be in (0, 1]", ratio));
  if (!(consistency_radius_m >= 0) || !std::isfinite(consistency_radius_m))
    return InvalidArgumentError(fmt::format(
        "LearnedMatchOptions.consistency_radius_m = {}: a length in metres, or 0 to turn the filter off",
        consistency_radius_m));
  if (!(consistency_tol_m >= 0) || !std::isfinite(consistency_tol_m))
    return InvalidArgumentError(
        fmt::format("LearnedMatchOptions.consistency_tol_m = {}: must be a length ≥ 0 in metres", consistency_tol_m));
  if (!(consistency_rel >= 0 && consistency_rel < 1))
    return InvalidArgumentError(fmt::format("LearnedMatchOptions.consistency_rel = {}: must be in [0, 1)", consistency_rel));
  if (consistency_support < 1)
    return InvalidArgumentError(
        fmt::format("LearnedMatchOptions.consistency_support = {}: must be at least 1", consistency_support));
  return OkStatus();
}

EmbeddedSamples EmbedSurface(const LearnedEmbeddingModel& model, std::span<const Eigen::Vector3f> points,
                             std::span<const Eigen::Vector3f> normals) {
  EmbeddedSamples e;
  e.samples = VoxelSample(points, normals, model.features.voxel_m);
  Eigen::MatrixXf x;
  ComputeLearnedFeatures(e.samples, model.features, &x);
  model.Evaluate(x, &e.embedding);
  return e;
}

EmbeddedSamples EmbedKeySurface(const LearnedEmbeddingModel& model, std::span<const Eigen::Vector3f> points,
                                std::span<const Eigen::Vector3f> normals, LearnedEmbeddingModel* fitted) {
  EmbeddedSamples e;
  e.samples = VoxelSample(points, normals, model.features.voxel_m);
  Eigen::MatrixXf x;
  ComputeLearnedFeatures(e.samples, model.features, &x);
  *fitted = model;
  if (model.fit_on_key) {
    Result<SpectralEmbedding> spectral =
        ComputeSpectralEmbedding(e.samples.points, {.dimensions = model.output_dim()});
    if (spectral.ok()) {
      Result<LearnedEmbeddingModel> refit = RefitLearnedEmbeddingOutput(model, x, spectral->coords, model.ridge);
      if (refit.ok()) *fitted = std::move(*refit);
    }
  }
  fitted->Evaluate(x, &e.embedding);
  return e;
}

void MatchEmbeddings(std::span<const Eigen::Vector3f> key_points, std::span<const Eigen::Vector3f> key_normals,
                     const Eigen::MatrixXf& key_embedding, std::span<const Eigen::Vector3f> data_points,
                     std::span<const Eigen::Vector3f> data_normals, const Eigen::MatrixXf& data_embedding,
                     const LearnedMatchOptions& o, std::vector<LearnedMatch>* out) {
  out->clear();
  const int nk = static_cast<int>(key_points.size()), nd = static_cast<int>(data_points.size());
  if (nk == 0 || nd == 0) return;
  const LearnedPointGrid data_grid(data_points, o.gate_m);
  // One sample's embedding contiguous (a column of the transposes; the rows of the column-major
  // matrices are strided). The squared distance is summed in index order (as Eigen's reduction of a
  // strided row did, so the matches are bit for bit those of the plain search) with a partial
  // distance search: once the running sum exceeds `bound` the candidate cannot become the nearest or
  // second-nearest (adding non-negative terms never lowers a rounded sum) and the rest is skipped,
  // returning +inf.
  const Eigen::MatrixXf key_t = key_embedding.transpose(), data_t = data_embedding.transpose();
  const int dim = static_cast<int>(key_t.rows());
  constexpr int kChunk = 8;
  const auto distance = [&](int k, int d, float bound) {
    const float* a = key_t.col(k).data();
    const float* b = data_t.col(d).data();
    float s = 0;
    for (int i = 0; i < dim; ++i) {
      const float t = a[i] - b[i];
      s += t * t;
      if ((i + 1) % kChunk == 0 && s > bound) return kInf;
    }
    return s;
  };
  // Key → data: nearest and second-nearest in embedding space among the gated candidates. Each
  // key sample (and below, each data sample) writes only its own slots, so the threads of
  // ParallelFor give the same result as one.
  std::vector<int> best_data(nk, -1);
  std::vector<float> ratio(nk, 1.0f);
  ParallelFor(static_cast<size_t>(nk), [&](size_t ki) {
    const int k = static_cast<int>(ki);
    thread_local std::vector<int> near;
    if (!key_points[k].allFinite() || !key_normals[k].allFinite()) return;
    data_grid.Radius(key_points[k], o.gate_m, &near);
    float d1 = kInf, d2 = kInf;
    int b = -1;
    for (int d : near) {
      if (!(key_normals[k].dot(data_normals[d]) > o.normal_gate)) continue;
      const float e = distance(k, d, d2);
      if (e < d1 || (e == d1 && d < b)) {
        d2 = d1;
        d1 = e;
        b = d;
      } else if (e < d2) {
        d2 = e;
      }
    }
    if (b < 0) return;
    ratio[k] = std::isfinite(d2) ? (d2 > 0 ? std::sqrt(d1 / d2) : 1.0f) : 0.0f;
    if (ratio[k] < o.ratio) best_data[k] = b;
  });
  // Data → key, over the same gates, for the mutual check: only for the data samples some key
  // sample chose (the others' best key is never read).
  std::vector<int> best_key(nd, -1);
  if (o.mutual) {
    const LearnedPointGrid key_grid(key_points, o.gate_m);
    std::vector<float> best_e(nd, kInf);
    std::vector<char> chosen(nd, 0);
    for (int k = 0; k < nk; ++k)
      if (best_data[k] >= 0) chosen[best_data[k]] = 1;
    ParallelFor(static_cast<size_t>(nd), [&](size_t di) {
      const int d = static_cast<int>(di);
      thread_local std::vector<int> near;
      if (!chosen[d]) return;
      key_grid.Radius(data_points[d], o.gate_m, &near);
      for (int k : near) {
        if (!(key_normals[k].dot(data_normals[d]) > o.normal_gate)) continue;
        const float e = distance(k, d, best_e[d]);
        if (e < best_e[d] || (e == best_e[d] && k < best_key[d])) {
          best_e[d] = e;
          best_key[d] = k;
        }
      }
    });
  }
  for (int k = 0; k < nk; ++k) {
    const int d = best_data[k];
    if (d < 0 || (o.mutual && best_key[d] != k)) continue;
    out->push_back({k, d, ratio[k]});
  }
  FilterConsistentMatches(key_points, data_points, o, out);
}

void FilterConsistentMatches(std::span<const Eigen::Vector3f> key_points, std::span<const Eigen::Vector3f> data_points,
                             const LearnedMatchOptions& o, std::vector<LearnedMatch>* matches) {
  const float radius = o.consistency_radius_m;
  if (!(radius > 0) || matches->empty()) return;
  const int n = static_cast<int>(matches->size());
  std::vector<Eigen::Vector3f> p(n), q(n);
  for (int i = 0; i < n; ++i) {
    p[i] = key_points[(*matches)[i].key];
    q[i] = data_points[(*matches)[i].data];
  }
  // Neighbour lists once, with whether each neighbour agrees (both fixed; only who is alive changes).
  const LearnedPointGrid grid(p, radius);
  std::vector<int> offset(n + 1, 0), near;
  std::vector<int> neighbour;
  std::vector<char> agrees;
  for (int i = 0; i < n; ++i) {
    grid.Radius(p[i], radius, &near);
    for (int j : near) {
      if (j == i) continue;
      const float dp = (p[i] - p[j]).norm(), dq = (q[i] - q[j]).norm();
      neighbour.push_back(j);
      agrees.push_back(std::abs(dp - dq) <= o.consistency_tol_m + o.consistency_rel * dp);
    }
    offset[i + 1] = static_cast<int>(neighbour.size());
  }
  std::vector<char> alive(n, 1), next(n, 1);
  for (int round = 0; round < 4; ++round) {
    bool changed = false;
    for (int i = 0; i < n; ++i) {
      next[i] = alive[i];
      if (!alive[i]) continue;
      int total = 0, support = 0;
      for (int e = offset[i]; e < offset[i + 1]; ++e) {
        if (!alive[neighbour[e]]) continue;
        ++total;
        support += agrees[e];
      }
      if (support < o.consistency_support || 2 * support < total) {
        next[i] = 0;
        changed = true;
      }
    }
    alive.swap(next);
    if (!changed) break;
  }
  int kept = 0;
  for (int i = 0; i < n; ++i)
    if (alive[i]) (*matches)[kept++] = (*matches)[i];
  matches->resize(kept);
}

std::string DefaultLearnedModelPath() {
  if (const char* env = std::getenv("HOLOCAP_CORR_MODEL"); env != nullptr && *env != '\0') return env;
  const std::filesystem::path local = "configs/models/corr.bin";
  if (std::filesystem::exists(local)) return local.string();
  return (std::filesystem::path(HOLOCAP_SOURCE_DIR) / local).string();
}

Result<std::unique_ptr<CorrespondenceSource>> MakeLearnedCorrespondenceSource(const LearnedSourceOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.match.Validate());
  HOLOCAP_ASSIGN_OR_RETURN(LearnedEmbeddingModel model, LoadLearnedEmbeddingModel(options.model_path));
  return std::unique_ptr<CorrespondenceSource>(std::make_unique<LearnedSource>(std::move(model), options.match));
}

}  // namespace holocap::solver
