// Launches of solver/kernels/learned_embedding.cl. See solver/learned_embedding_device.h.
#include "solver/learned_embedding_device.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/cl/buffer.h"
#include "core/cl/depth_to_vertex.h"
#include "core/cl/cl_status.h"
#include "core/cl/kernel_args.h"
#include "core/parallel_for.h"
#include "solver/learned_point_grid.h"

namespace holocap::solver {
namespace {

template <class T>
Result<cl::Buffer<T>> Upload(const cl::Context& ctx, std::span<const T> data) {
  HOLOCAP_ASSIGN_OR_RETURN(auto b, cl::Buffer<T>::Create(ctx, std::max<size_t>(1, data.size()), CL_MEM_READ_ONLY));
  if (!data.empty()) HOLOCAP_RETURN_IF_ERROR(b.Write(ctx, data));
  return b;
}

}  // namespace

Status EmbedSamplesOnDevice(cl::ProgramRegistry& registry, const LearnedEmbeddingModel& model,
                            const OrientedSamples& samples, Eigen::MatrixXf* features, Eigen::MatrixXf* embedding) {
  if (embedding == nullptr) return InvalidArgumentError("EmbedSamplesOnDevice: embedding must not be null");
  HOLOCAP_RETURN_IF_ERROR(model.Validate());
  const LearnedFeatureOptions& fo = model.features;
  const int dim = FeatureDimension(fo), out_dim = model.output_dim(), match_dim = model.match_dim();
  if (dim > 64 || fo.shells > 8 || out_dim > 64)
    return InvalidArgumentError(fmt::format("EmbedSamplesOnDevice: {} features and {} outputs; the kernel takes at most "
                                            "64 features (8 shells) and 64 outputs", dim, out_dim));
  const int n = static_cast<int>(samples.points.size());
  if (samples.normals.size() != samples.points.size())
    return InvalidArgumentError("EmbedSamplesOnDevice: samples need one normal per point");
  embedding->resize(n, match_dim);
  if (features != nullptr) features->resize(n, dim);
  if (n == 0) return OkStatus();
  const cl::Context& ctx = registry.context();
  std::vector<cl::Float4> p(n), q(n);
  for (int i = 0; i < n; ++i) {
    p[i] = {samples.points[i].x(), samples.points[i].y(), samples.points[i].z(), 1.0f};
    q[i] = {samples.normals[i].x(), samples.normals[i].y(), samples.normals[i].z(), 0.0f};
  }
  // CSR neighbour lists: each sample's list on its own (ParallelFor), then joined in sample order.
  std::vector<cl_int> offsets(n + 1, 0), neighbours;
  const LearnedPointGrid grid(samples.points, fo.radius_m);
  std::vector<std::vector<int>> lists(n);
  ParallelFor(static_cast<size_t>(n), [&](size_t i) { grid.Radius(samples.points[i], fo.radius_m, &lists[i]); });
  for (int i = 0; i < n; ++i) offsets[i + 1] = offsets[i] + static_cast<cl_int>(lists[i].size());
  neighbours.resize(static_cast<size_t>(offsets[n]));
  for (int i = 0; i < n; ++i) std::copy(lists[i].begin(), lists[i].end(), neighbours.begin() + offsets[i]);
  HOLOCAP_ASSIGN_OR_RETURN(auto points, Upload<cl::Float4>(ctx, p));
  HOLOCAP_ASSIGN_OR_RETURN(auto normals, Upload<cl::Float4>(ctx, q));
  HOLOCAP_ASSIGN_OR_RETURN(auto offsets_b, Upload<cl_int>(ctx, offsets));
  HOLOCAP_ASSIGN_OR_RETURN(auto neighbours_b, Upload<cl_int>(ctx, neighbours));
  // The lift for the kernel: Fourier features padded to a multiple of 8 (zero weights, so the
  // padding adds nothing), Ω transposed (in_dim × lifted) and W without its bias column, row-major.
  const bool fourier = model.kind == LearnedModelKind::kFourier;
  const int lifted = model.lifted_dim();
  const int lifted_padded = fourier ? (lifted + 7) / 8 * 8 : lifted;
  std::vector<float> omega(fourier ? static_cast<size_t>(dim) * lifted_padded : 1, 0.0f);
  std::vector<float> phase(fourier ? lifted_padded : 1, 0.0f);
  std::vector<float> weights(static_cast<size_t>(out_dim) * lifted_padded, 0.0f), bias(out_dim);
  if (fourier) {
    for (int j = 0; j < lifted; ++j) {
      phase[j] = model.phase[j];
      for (int k = 0; k < dim; ++k) omega[static_cast<size_t>(k) * lifted_padded + j] = model.omega(j, k);
    }
  }
  for (int o = 0; o < out_dim; ++o) {
    for (int j = 0; j < lifted; ++j) weights[static_cast<size_t>(o) * lifted_padded + j] = model.weights(o, j);
    bias[o] = model.weights(o, lifted);
  }
  const float scale = fourier ? std::sqrt(2.0f / static_cast<float>(lifted)) : 1.0f;
  HOLOCAP_ASSIGN_OR_RETURN(auto mean, Upload<float>(ctx, std::span<const float>(model.mean.data(), model.mean.size())));
  HOLOCAP_ASSIGN_OR_RETURN(auto inv_std, Upload<float>(ctx, std::span<const float>(model.inv_std.data(), model.inv_std.size())));
  HOLOCAP_ASSIGN_OR_RETURN(auto omega_b, Upload<float>(ctx, omega));
  HOLOCAP_ASSIGN_OR_RETURN(auto phase_b, Upload<float>(ctx, phase));
  HOLOCAP_ASSIGN_OR_RETURN(auto weights_b, Upload<float>(ctx, weights));
  HOLOCAP_ASSIGN_OR_RETURN(auto bias_b, Upload<float>(ctx, bias));
  HOLOCAP_ASSIGN_OR_RETURN(auto feature_b, cl::Buffer<float>::Create(ctx, static_cast<size_t>(n) * dim));
  HOLOCAP_ASSIGN_OR_RETURN(auto embed_b, cl::Buffer<float>::Create(ctx, static_cast<size_t>(n) * match_dim, CL_MEM_WRITE_ONLY));
  constexpr size_t kGroup = 64;
  const size_t global = (static_cast<size_t>(n) + kGroup - 1) / kGroup * kGroup;
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel fk, registry.GetKernel("learned_embedding", "learned_features", {}));
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(fk, points.get(), normals.get(), offsets_b.get(), neighbours_b.get(),
                                            static_cast<cl_int>(n), fo.radius_m, static_cast<cl_int>(fo.shells),
                                            static_cast<cl_int>(fo.bins), feature_b.get()));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(
      ctx.queue().enqueueNDRangeKernel(fk, ::cl::NullRange, ::cl::NDRange(global), ::cl::NDRange(kGroup))));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel ek, registry.GetKernel("learned_embedding", "learned_embed", {}));
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(ek, feature_b.get(), static_cast<cl_int>(n), static_cast<cl_int>(dim),
                                            static_cast<cl_int>(model.kind), static_cast<cl_int>(lifted_padded),
                                            static_cast<cl_int>(out_dim), mean.get(), inv_std.get(), omega_b.get(),
                                            phase_b.get(), weights_b.get(), bias_b.get(), scale, model.descriptor_weight,
                                            static_cast<cl_int>(match_dim), embed_b.get()));
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(
      ctx.queue().enqueueNDRangeKernel(ek, ::cl::NullRange, ::cl::NDRange(global), ::cl::NDRange(kGroup))));
  std::vector<float> host(static_cast<size_t>(n) * match_dim);
  HOLOCAP_RETURN_IF_ERROR(embed_b.Read(ctx, host));
  *embedding = Eigen::Map<Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(host.data(), n, match_dim);
  if (features != nullptr) {
    std::vector<float> fh(static_cast<size_t>(n) * dim);
    HOLOCAP_RETURN_IF_ERROR(feature_b.Read(ctx, fh));
    *features = Eigen::Map<Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(fh.data(), n, dim);
  }
  return OkStatus();
}

}  // namespace holocap::solver
