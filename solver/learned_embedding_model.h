// LearnedEmbeddingModel: the small regressor from a local descriptor (solver/learned_features.h)
// to spectral-embedding coordinates (solver/spectral_embedding.h) of the learned correspondences
// (algorithm.md §2.5, issue #11). Two kinds, both ridge regression on standardised inputs
// x̂ = (x − mean) ⊙ inv_std:
//   linear   y = W [x̂; 1]
//   fourier  y = W [z(x̂); 1], z(x̂) = √(2/D) cos(Ω x̂ + b), Ω ~ N(0, 1/bandwidth²), b ~ U[0, 2π)
//            (random Fourier features of a Gaussian kernel, D = `fourier_features`).
// The model carries the feature options it was trained with, so run time computes the same
// descriptor. With `fit_on_key` set, run time refits W (RefitLearnedEmbeddingOutput) on each key
// surface against that surface's own Laplacian eigenmap, keeping the file's input standardisation
// and random features: the offline training then chooses the basis and the hyper-parameters, and
// the embedding is learned per subject (see solver/learned_correspondence_source.h). Files are written by `holocap train correspondences` (configs/models/corr.bin);
// the format is in docs/formats.md ("corr.bin").
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(LearnedEmbeddingModel m, LoadLearnedEmbeddingModel("configs/models/corr.bin"));
//   Eigen::MatrixXf y;
//   m.Evaluate(features, &y);  // #points × m.match_dim()
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>

#include "core/status.h"
#include "solver/learned_features.h"

namespace holocap::solver {

enum class LearnedModelKind : uint32_t { kLinear = 1, kFourier = 2 };

struct LearnedFitOptions {
  LearnedModelKind kind = LearnedModelKind::kFourier;
  int fourier_features = 512;  // D
  float bandwidth = 4.0f;      // of the Gaussian kernel, in standardised input units
  float ridge = 1e-3f;         // λ of ‖W‖² (times the sample count)
  uint64_t seed = 1;
  Status Validate() const;  // kInvalidArgument naming the field
};

struct LearnedEmbeddingModel {
  static constexpr uint32_t kFormatVersion = 1;
  LearnedModelKind kind = LearnedModelKind::kLinear;
  LearnedFeatureOptions features;
  Eigen::VectorXf mean, inv_std;   // input_dim
  Eigen::MatrixXf omega;           // fourier: D × input_dim
  Eigen::VectorXf phase;           // fourier: D
  Eigen::MatrixXf weights;         // output_dim × (lifted_dim + 1)
  bool fit_on_key = false;         // refit weights on each key surface (see the file comment)
  // > 0: the matching space also holds descriptor_weight · x̂ after the output_dim regressed
  // coordinates (the descriptor itself next to its learned spectral coordinates).
  float descriptor_weight = 0.0f;
  float ridge = 1e-3f;             // λ of the fit (used again by the refit)

  int input_dim() const { return static_cast<int>(mean.size()); }
  int output_dim() const { return static_cast<int>(weights.rows()); }  // regressed coordinates
  int match_dim() const { return output_dim() + (descriptor_weight > 0 ? input_dim() : 0); }
  int lifted_dim() const { return kind == LearnedModelKind::kFourier ? static_cast<int>(omega.rows()) : input_dim(); }
  // The lifted input [x̂; 1] or [z(x̂); 1] of each row of x (#points × input_dim).
  void Lift(const Eigen::MatrixXf& x, Eigen::MatrixXf* lifted) const;
  // y = rows of the embedding (#points × match_dim). x must have input_dim columns.
  void Evaluate(const Eigen::MatrixXf& x, Eigen::MatrixXf* y) const;
  // kInvalidArgument when the arrays' sizes disagree or a value is not finite.
  Status Validate() const;
};

// Ridge regression of y (#samples × output_dim) on x (#samples × input_dim).
Result<LearnedEmbeddingModel> FitLearnedEmbeddingModel(const Eigen::MatrixXf& x, const Eigen::MatrixXf& y,
                                                       const LearnedFeatureOptions& features,
                                                       const LearnedFitOptions& options);

// The same model with W refitted to (x, y) by ridge regression with `ridge`; the standardisation
// and random features are kept. kInvalidArgument for sizes that do not match the model.
Result<LearnedEmbeddingModel> RefitLearnedEmbeddingOutput(const LearnedEmbeddingModel& basis, const Eigen::MatrixXf& x,
                                                          const Eigen::MatrixXf& y, float ridge);

// Versioned binary file (docs/formats.md). Load: kNotFound for a missing file, kDataLoss for a
// file that is not a model, has another format version, is truncated or fails its checksum, each
// naming the path and suggesting `holocap train correspondences`.
Status SaveLearnedEmbeddingModel(const LearnedEmbeddingModel& model, const std::string& path);
Result<LearnedEmbeddingModel> LoadLearnedEmbeddingModel(const std::string& path);

}  // namespace holocap::solver
