// The learned correspondence source (algorithm.md §2.5 [proposal], issue #11): key-mesh vertices
// and data points are resampled on the model's voxel grid, described by the rotation-invariant
// local descriptor (solver/learned_features.h) and mapped by the trained model
// (solver/learned_embedding_model.h, configs/models/corr.bin) to an approximation of their
// spectral embedding (solver/spectral_embedding.h). A key sample and a data sample pair up when
//   - the data sample lies within gate_m of the key sample's predicted (warped) position and their
//     normals agree (ñ·n_d > normal_gate): rejection against the predicted warp and by normals;
//   - it is the key sample's nearest neighbour in embedding space among those candidates, and the
//     ratio of the nearest to the second-nearest embedding distance is below `ratio`;
//   - the key sample is, in turn, the data sample's nearest neighbour among the key samples that
//     pass the same gates (mutual nearest neighbours);
//   - when consistency_radius_m > 0, the pair agrees with its neighbouring pairs
//     (FilterConsistentMatches): a near-isometric motion keeps the distance between two nearby
//     key points close to the distance between their data points.
// Confidence = 1 − (that distance ratio). The key samples' embedding depends only on the key
// surface and is cached between calls with the same key vertices; so is, for a model with
// fit_on_key, the per-key refit of its weights (EmbedKeySurface). The data samples' embedding is
// cached by the data cloud's content (TrackNonRigid re-queries the source before each forward
// iteration with the same cloud and a new predicted warp).
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(auto source, MakeLearnedCorrespondenceSource({.model_path = DefaultLearnedModelPath()}));
//   HOLOCAP_RETURN_IF_ERROR(source->Find(query, &pairs));
#pragma once

#include <Eigen/Core>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/status.h"
#include "solver/correspondence_source.h"
#include "solver/learned_embedding_model.h"
#include "solver/learned_features.h"

namespace holocap::solver {

struct LearnedMatchOptions {
  float gate_m = 0.20f;       // data within this distance of the predicted key position
  float normal_gate = 0.5f;   // ñ·n_d must exceed this
  float ratio = 0.7f;         // nearest / second-nearest embedding distance must be below this
  bool mutual = true;
  // Pairwise consistency (FilterConsistentMatches); 0 turns it off.
  float consistency_radius_m = 0.0f;  // pairs whose key points lie this close are neighbours
  float consistency_tol_m = 0.02f;    // | |p_i − p_j| − |q_i − q_j| | allowed, plus consistency_rel × |p_i − p_j|
  float consistency_rel = 0.1f;
  int consistency_support = 2;        // agreeing neighbours a pair needs (and at least half of them)
  Status Validate() const;    // kInvalidArgument naming the field
};

struct LearnedSourceOptions {
  std::string model_path;     // a corr.bin (DefaultLearnedModelPath())
  LearnedMatchOptions match;
};

// Resampled points with their descriptors' embedding (rows match samples).
struct EmbeddedSamples {
  OrientedSamples samples;
  Eigen::MatrixXf embedding;  // #samples × model.match_dim()
};
EmbeddedSamples EmbedSurface(const LearnedEmbeddingModel& model, std::span<const Eigen::Vector3f> points,
                             std::span<const Eigen::Vector3f> normals);

// The key side: as EmbedSurface, but for a model with fit_on_key the weights are first refitted on
// these samples against their own Laplacian eigenmap (ComputeSpectralEmbedding with
// model.output_dim() dimensions); *fitted receives the model used (for the data side). A surface
// too small for the eigensolve keeps the file's weights.
EmbeddedSamples EmbedKeySurface(const LearnedEmbeddingModel& model, std::span<const Eigen::Vector3f> points,
                                std::span<const Eigen::Vector3f> normals, LearnedEmbeddingModel* fitted);

struct LearnedMatch {
  int key = -1;        // key sample
  int data = -1;       // data sample
  float ratio = 0;     // nearest / second-nearest embedding distance (0 when alone)
};
// Matching of key samples (at their predicted world positions/normals) against data samples; see
// the file comment. Deterministic. A partial distance search (a candidate is dropped once its
// running squared distance exceeds the second-nearest so far) and a data→key pass only over the
// data samples some key sample chose give exactly the matches of the plain all-pairs search.
void MatchEmbeddings(std::span<const Eigen::Vector3f> key_points, std::span<const Eigen::Vector3f> key_normals,
                     const Eigen::MatrixXf& key_embedding, std::span<const Eigen::Vector3f> data_points,
                     std::span<const Eigen::Vector3f> data_normals, const Eigen::MatrixXf& data_embedding,
                     const LearnedMatchOptions& options, std::vector<LearnedMatch>* out);

// Geometric verification of matches (an outlier filter; no learned part). Pair i = (p_i, q_i) with
// p_i = key_points[key], q_i = data_points[data]. Its neighbours are the pairs j with
// |p_i − p_j| ≤ consistency_radius_m; j agrees with i when the distance is preserved,
// | |p_i − p_j| − |q_i − q_j| | ≤ consistency_tol_m + consistency_rel·|p_i − p_j| (local
// near-isometry: articulated and cloth motion bend at a larger scale than the radius). A pair is
// kept when at least consistency_support neighbours agree and they are at least half of its
// neighbours. Rounds repeat over the survivors (all pairs decided from the same set each round, so
// the result does not depend on the order) until nothing changes, at most 4. Keeps the survivors'
// order. Does nothing when consistency_radius_m is 0.
void FilterConsistentMatches(std::span<const Eigen::Vector3f> key_points, std::span<const Eigen::Vector3f> data_points,
                             const LearnedMatchOptions& options, std::vector<LearnedMatch>* matches);

// $HOLOCAP_CORR_MODEL if set, else configs/models/corr.bin under the current directory if it
// exists, else under the source tree this build was configured from.
std::string DefaultLearnedModelPath();

// Loads the model (kNotFound / kDataLoss from LoadLearnedEmbeddingModel, with the path).
Result<std::unique_ptr<CorrespondenceSource>> MakeLearnedCorrespondenceSource(const LearnedSourceOptions& options);

}  // namespace holocap::solver
