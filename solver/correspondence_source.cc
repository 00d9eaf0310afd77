// The none and prediction correspondence sources and the by-name factory (learned: solver/learned_correspondence_source.cc). See solver/correspondence_source.h.
#include "solver/correspondence_source.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "solver/learned_correspondence_source.h"

namespace holocap::solver {

Status CheckCorrespondenceQuery(const CorrespondenceQuery& q, Correspondences* out) {
  if (out == nullptr) return InvalidArgumentError("CorrespondenceSource::Find: out must not be null");
  if (q.graph == nullptr || q.predicted == nullptr || q.data == nullptr || q.data_index == nullptr)
    return InvalidArgumentError("CorrespondenceQuery: graph, predicted, data and data_index must be set");
  const size_t nv = q.key_vertices.size();
  if (q.key_normals.size() != nv || q.graph->vertex_nodes.size() != nv || q.graph->vertex_weights.size() != nv)
    return InvalidArgumentError(fmt::format("CorrespondenceQuery: {} key vertices but {} normals and a graph skinning {}",
                                            nv, q.key_normals.size(), q.graph->vertex_nodes.size()));
  if (q.predicted->num_nodes() != q.graph->num_nodes() ||
      q.predicted->node_translations.size() != q.predicted->node_rotations.size())
    return InvalidArgumentError(fmt::format("CorrespondenceQuery.predicted: {} nodes, the graph has {}",
                                            q.predicted->num_nodes(), q.graph->num_nodes()));
  if (q.data_index->size() > q.data->size())
    return InvalidArgumentError("CorrespondenceQuery.data_index: indexes more points than data holds");
  return OkStatus();
}

namespace {

Status CheckQuery(const CorrespondenceQuery& q, Correspondences* out) { return CheckCorrespondenceQuery(q, out); }

class NoSource final : public CorrespondenceSource {
 public:
  std::string_view name() const override { return "none"; }
  Status Find(const CorrespondenceQuery& query, Correspondences* out) const override {
    HOLOCAP_RETURN_IF_ERROR(CheckQuery(query, out));
    out->clear();
    return OkStatus();
  }
};

class PredictionSource final : public CorrespondenceSource {
 public:
  explicit PredictionSource(const PredictionSourceOptions& options) : options_(options) {}
  std::string_view name() const override { return "prediction"; }
  Status Find(const CorrespondenceQuery& q, Correspondences* out) const override {
    HOLOCAP_RETURN_IF_ERROR(CheckQuery(q, out));
    out->clear();
    const fusion::DeformationGraph& g = *q.graph;
    for (size_t v = 0; v < q.key_vertices.size(); v += options_.vertex_stride) {
      const Eigen::Vector3f p =
          fusion::WarpPoint(g, *q.predicted, g.vertex_nodes[v], g.vertex_weights[v], q.key_vertices[v]);
      const Eigen::Vector3f n = fusion::WarpNormal(*q.predicted, g.vertex_nodes[v], g.vertex_weights[v], q.key_normals[v]);
      if (!p.allFinite() || !n.allFinite()) continue;
      const PointIndex::Neighbour nb = q.data_index->Nearest(p, options_.radius_m);
      if (nb.index < 0) continue;
      const float dot = n.dot(q.data->normals[nb.index]);
      if (!(dot > options_.normal_gate)) continue;
      const float confidence = dot * (1.0f - std::sqrt(nb.distance_sq) / options_.radius_m);
      if (!(confidence > 0.0f)) continue;
      out->push_back({static_cast<int32_t>(v), q.data->points[nb.index], confidence});
    }
    return OkStatus();
  }

 private:
  PredictionSourceOptions options_;
};

}  // namespace

Status PredictionSourceOptions::Validate() const {
  if (!(radius_m > 0.0f) || !std::isfinite(radius_m))
    return InvalidArgumentError(fmt::format("PredictionSourceOptions.radius_m = {}: must be a positive length in metres", radius_m));
  if (!(normal_gate >= -1.0f && normal_gate <= 1.0f))
    return InvalidArgumentError(fmt::format("PredictionSourceOptions.normal_gate = {}: a cosine in [-1, 1]", normal_gate));
  if (vertex_stride < 1)
    return InvalidArgumentError(fmt::format("PredictionSourceOptions.vertex_stride = {}: must be >= 1", vertex_stride));
  return OkStatus();
}

std::unique_ptr<CorrespondenceSource> MakeNoCorrespondenceSource() { return std::make_unique<NoSource>(); }

Result<std::unique_ptr<CorrespondenceSource>> MakePredictionCorrespondenceSource(const PredictionSourceOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  return std::unique_ptr<CorrespondenceSource>(std::make_unique<PredictionSource>(options));
}

Result<std::unique_ptr<CorrespondenceSource>> MakeCorrespondenceSource(std::string_view name) {
  return MakeCorrespondenceSource(name, LearnedMatchOptions{});
}

Result<std::unique_ptr<CorrespondenceSource>> MakeCorrespondenceSource(std::string_view name,
                                                                       const LearnedMatchOptions& learned_match) {
  if (name == "none") return MakeNoCorrespondenceSource();
  if (name == "prediction") return MakePredictionCorrespondenceSource();
  if (name == "learned") {
    Result<std::unique_ptr<CorrespondenceSource>> learned =
        MakeLearnedCorrespondenceSource({.model_path = DefaultLearnedModelPath(), .match = learned_match});
    if (!learned.ok())
      return learned.status().WithContext("correspondence source 'learned' (set HOLOCAP_CORR_MODEL to another corr.bin)");
    return learned;
  }
  return InvalidArgumentError(
      fmt::format("unknown correspondence source '{}': use 'none', 'prediction' or 'learned'", name));
}

}  // namespace holocap::solver
