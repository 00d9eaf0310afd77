// CorrespondenceSource: where the non-rigid tracker (solver/non_rigid_matching.h) gets the sparse /
// dense 3D correspondences of algorithm.md §2.4–§2.5 before the forward pass. A source sees the key
// surface, its graph, the predicted warp (the previous frame's result after the rigid
// pre-alignment) and the data cloud, and returns key vertex → data point pairs with confidences
// (solver/correspondences.h); the solve applies the robust φ of §5.9, so outliers are tolerated.
//
// Implementations:
//   none        no pairs.
//   prediction  the previous frame's warp prediction: each predicted warped key vertex takes the
//               nearest data point within `radius_m` whose normal agrees (ñ·n_d > normal_gate);
//               confidence = (ñ·n_d) · (1 − d/radius_m). Honest and cheap, but it is closest-point
//               association, so it helps only as far as the prediction is close (§2.4 [proposal]).
//   learned     the learned spectral embedding of §2.5 (issue #11): mutual nearest neighbours in
//               the embedding a trained model (configs/models/corr.bin) gives a local descriptor,
//               gated by the predicted warp and normals (solver/learned_correspondence_source.h).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<CorrespondenceSource> source, MakeCorrespondenceSource("prediction"));
//   Correspondences pairs;
//   HOLOCAP_RETURN_IF_ERROR(source->Find(query, &pairs));
#pragma once

#include <Eigen/Core>
#include <memory>
#include <span>
#include <string_view>

#include "core/cl/program_registry.h"
#include "core/status.h"
#include "fusion/deformation_graph.h"
#include "fusion/warp_field.h"
#include "solver/correspondences.h"
#include "solver/data_cloud.h"
#include "solver/point_index.h"

namespace holocap::solver {

// What a source may look at. All references must outlive the Find call.
struct CorrespondenceQuery {
  std::span<const Eigen::Vector3f> key_vertices;  // #V key-model space
  std::span<const Eigen::Vector3f> key_normals;   // #V unit
  const fusion::DeformationGraph* graph = nullptr;
  const fusion::WarpField* predicted = nullptr;   // the warp the pairs are predicted with
  const DataCloud* data = nullptr;                // world frame
  const PointIndex* data_index = nullptr;         // over data->points
  // Optional: the device a source with kernels runs them on (the learned source's data-side
  // descriptors and embedding); null runs everything on the host. Holds solver::EmbeddedKernels().
  cl::ProgramRegistry* registry = nullptr;
};

class CorrespondenceSource {
 public:
  virtual ~CorrespondenceSource() = default;
  virtual std::string_view name() const = 0;
  // Replaces *out with the pairs found (possibly none). kInvalidArgument for an incomplete query
  // (null members, #V differing between vertices, normals and graph, a warp of the wrong size).
  [[nodiscard]] virtual Status Find(const CorrespondenceQuery& query, Correspondences* out) const = 0;
};

struct PredictionSourceOptions {
  float radius_m = 0.10f;     // search radius around each predicted vertex
  float normal_gate = 0.5f;   // ñ·n_d must exceed this
  int vertex_stride = 1;      // every stride-th key vertex asks
  // kInvalidArgument naming the field.
  Status Validate() const;
};

// OkStatus for a complete query; the kInvalidArgument of Find otherwise (shared by every source).
Status CheckCorrespondenceQuery(const CorrespondenceQuery& query, Correspondences* out);

std::unique_ptr<CorrespondenceSource> MakeNoCorrespondenceSource();
Result<std::unique_ptr<CorrespondenceSource>> MakePredictionCorrespondenceSource(const PredictionSourceOptions& options = {});

// By name: "none", "prediction" (default options), "learned" (the model at DefaultLearnedModelPath(),
// matching with `learned`; its kNotFound / kDataLoss when it is missing or bad). kInvalidArgument for
// any other name, listing the choices.
struct LearnedMatchOptions;  // solver/learned_correspondence_source.h
Result<std::unique_ptr<CorrespondenceSource>> MakeCorrespondenceSource(std::string_view name);
Result<std::unique_ptr<CorrespondenceSource>> MakeCorrespondenceSource(std::string_view name,
                                                                       const LearnedMatchOptions& learned);

}  // namespace holocap::solver
