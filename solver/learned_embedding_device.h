// The learned correspondence descriptor and embedding on the OpenCL device
// (solver/kernels/learned_embedding.cl, issue #11): the same computation as ComputeLearnedFeatures
// (solver/learned_features.h) and LearnedEmbeddingModel::Evaluate, checked against them in
// tests/solver/learned_correspondence_test.cc. The neighbour lists are built on the host with the
// same grid (LearnedPointGrid), uploaded as CSR; features and embedding stay on the device between
// the two kernels and only the embedding is read back.
//
// Example usage:
//   Eigen::MatrixXf features, embedding;
//   HOLOCAP_RETURN_IF_ERROR(EmbedSamplesOnDevice(registry, model, samples, &features, &embedding));
#pragma once

#include <Eigen/Core>

#include "core/cl/program_registry.h"
#include "core/status.h"
#include "solver/learned_embedding_model.h"
#include "solver/learned_features.h"

namespace holocap::solver {

// Descriptors (#samples × FeatureDimension; read back only when `features` is not null) and the
// embedding (#samples × output_dim) of `samples`. kInvalidArgument when the model exceeds the
// kernel's bounds (64 features, 64 outputs) or is invalid.
Status EmbedSamplesOnDevice(cl::ProgramRegistry& registry, const LearnedEmbeddingModel& model,
                            const OrientedSamples& samples, Eigen::MatrixXf* features, Eigen::MatrixXf* embedding);

}  // namespace holocap::solver
