// PhotometricRefiner: launcher of atlas/kernels/photometric_refine.cl. See photometric_refine.h.
#include "atlas/photometric_refine.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/cl/enqueue.h"
#include "core/cl/kernel_args.h"

namespace holocap::atlas {
namespace {

constexpr int kMaxSteps = 16;  // REFINE_MAX_STEPS

}  // namespace

Status RefineOptions::Validate() const {
  auto finite_in = [](float v, float lo, float hi) { return std::isfinite(v) && v >= lo && v <= hi; };
  if (!finite_in(range_m, 1e-5f, 0.05f) || range_m <= 0)
    return InvalidArgumentError(fmt::format("refine.range_m = {}: must be in (0, 0.05] metres (0.006 is the default)", range_m));
  if (steps < 2 || steps > kMaxSteps)
    return InvalidArgumentError(fmt::format("refine.steps = {}: must be in [2, {}] (the coarse search takes every "
                                            "second offset)", steps, kMaxSteps));
  if (!finite_in(patch_m, 0.0f, 0.05f))
    return InvalidArgumentError(fmt::format("refine.patch_m = {}: must be in [0, 0.05] metres", patch_m));
  if (!finite_in(min_contrast, 0.0f, 442.0f))
    return InvalidArgumentError(fmt::format("refine.min_contrast = {}: must be in [0, 442] sRGB levels", min_contrast));
  if (!finite_in(min_distinctness, 0.0f, 1.0f))
    return InvalidArgumentError(fmt::format("refine.min_distinctness = {}: must be in [0, 1]", min_distinctness));
  if (!finite_in(min_normal_dot, 0.0f, 0.999f))
    return InvalidArgumentError(fmt::format("refine.min_normal_dot = {}: must be in [0, 1)", min_normal_dot));
  if (!finite_in(visibility_tolerance_m, 1e-4f, 0.5f))
    return InvalidArgumentError(fmt::format("refine.visibility_tolerance_m = {}: must be in (0, 0.5] metres",
                                            visibility_tolerance_m));
  if (min_views < 2 || min_views > kMaxAtlasViews)
    return InvalidArgumentError(fmt::format("refine.min_views = {}: must be in [2, {}] (photo-consistency compares views)",
                                            min_views, kMaxAtlasViews));
  if (!finite_in(smooth_weight, 0.0f, 1e6f))
    return InvalidArgumentError(fmt::format("refine.smooth_weight = {}: must be >= 0", smooth_weight));
  if (smooth_iterations < 0 || smooth_iterations > 1000)
    return InvalidArgumentError(fmt::format("refine.smooth_iterations = {}: must be in [0, 1000]", smooth_iterations));
  return OkStatus();
}

void MeshAdjacency(const TriangleMesh& mesh, std::vector<int>* start, std::vector<int>* neighbours) {
  // Counting sort of the directed edges by their first vertex, then each vertex's run sorted and
  // de-duplicated in place (an interior edge comes from both of its triangles).
  const size_t nv = mesh.vertices.size();
  std::vector<int> count(nv + 1, 0);
  auto valid = [nv](int a, int b) { return a != b && a >= 0 && b >= 0 && static_cast<size_t>(a) < nv && static_cast<size_t>(b) < nv; };
  for (const Eigen::Vector3i& f : mesh.triangles)
    for (int e = 0; e < 3; ++e) {
      const int a = f[e], b = f[(e + 1) % 3];
      if (!valid(a, b)) continue;
      ++count[a + 1];
      ++count[b + 1];
    }
  for (size_t v = 0; v < nv; ++v) count[v + 1] += count[v];
  std::vector<int> fill(count.begin(), count.end() - 1);
  std::vector<int> raw(count[nv]);
  for (const Eigen::Vector3i& f : mesh.triangles)
    for (int e = 0; e < 3; ++e) {
      const int a = f[e], b = f[(e + 1) % 3];
      if (!valid(a, b)) continue;
      raw[fill[a]++] = b;
      raw[fill[b]++] = a;
    }
  start->assign(nv + 1, 0);
  neighbours->clear();
  neighbours->reserve(raw.size() / 2 + nv);
  for (size_t v = 0; v < nv; ++v) {
    auto first = raw.begin() + count[v], last = raw.begin() + count[v + 1];
    std::sort(first, last);
    (*start)[v] = static_cast<int>(neighbours->size());
    for (auto it = first; it != last; ++it)
      if (it == first || *it != *(it - 1)) neighbours->push_back(*it);
  }
  (*start)[nv] = static_cast<int>(neighbours->size());
}

Result<PhotometricRefiner> PhotometricRefiner::Create(cl::ProgramRegistry& registry, const RefineOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  PhotometricRefiner r;
  r.context_ = registry.context();
  r.options_ = options;
  HOLOCAP_ASSIGN_OR_RETURN(r.offsets_, registry.GetKernel("photometric_refine", "photometric_offsets", {}));
  HOLOCAP_ASSIGN_OR_RETURN(r.smooth_, registry.GetKernel("photometric_refine", "smooth_offsets", {}));
  HOLOCAP_ASSIGN_OR_RETURN(r.apply_, registry.GetKernel("photometric_refine", "apply_offsets", {}));
  HOLOCAP_ASSIGN_OR_RETURN(r.packed_, PackedAtlasViews::Create(registry));
  return r;
}

Status PhotometricRefiner::Refine(const fusion::DeviceViews& views, const calib::Rig& rig, TriangleMesh* mesh,
                                  RefineReport* report) {
  if (mesh == nullptr) return InvalidArgumentError("PhotometricRefiner::Refine: `mesh` is null");
  if (report != nullptr) *report = RefineReport{.vertices = static_cast<int>(mesh->vertices.size())};
  if (mesh->triangles.empty() || views.views.empty()) return OkStatus();
  const auto t0 = std::chrono::steady_clock::now();
  HOLOCAP_RETURN_IF_ERROR(packed_.Pack(views, rig, "PhotometricRefiner::Refine"));
  HOLOCAP_RETURN_IF_ERROR(Refine(packed_, mesh, report));
  if (report != nullptr) report->ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return OkStatus();
}

Status PhotometricRefiner::Refine(const PackedAtlasViews& packed, TriangleMesh* mesh, RefineReport* report) {
  if (mesh == nullptr) return InvalidArgumentError("PhotometricRefiner::Refine: `mesh` is null");
  const auto t0 = std::chrono::steady_clock::now();
  const size_t nv = mesh->vertices.size();
  RefineReport local;
  local.vertices = static_cast<int>(nv);
  if (report != nullptr) *report = local;
  if (mesh->triangles.empty() || packed.num_views() == 0) return OkStatus();
  std::vector<cl_float4> v4, n4;
  HOLOCAP_RETURN_IF_ERROR(PackMeshVertices(*mesh, "PhotometricRefiner::Refine",
                                           "the refinement moves vertices along one unit normal each", &v4, &n4));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv, &vertices_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv, &normals_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv, &targets_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv, &offsets_a_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv, &offsets_b_));
  HOLOCAP_RETURN_IF_ERROR(vertices_.Write(context_, v4));
  HOLOCAP_RETURN_IF_ERROR(normals_.Write(context_, n4));
  num_vertices_ = nv;

  const cl_int n = static_cast<cl_int>(nv);
  const RefineOptions& o = options_;
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(
      offsets_, vertices_.get(), normals_.get(), n, packed.views().get(), static_cast<cl_int>(packed.num_views()),
      packed.depth().get(), packed.rgba().get(), o.visibility_tolerance_m, o.min_normal_dot, o.range_m,
      static_cast<cl_int>(o.steps), o.patch_m, o.min_contrast, o.min_distinctness, static_cast<cl_int>(o.min_views),
      targets_.get()));
  HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, offsets_, nv));
  const ::cl::CommandQueue& q = context_.queue();
  // The mesh's edges are gathered on the host while the device searches the offsets (the queue is
  // in order: the adjacency's upload waits for the search, the sweeps for the upload).
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(q.flush()));
  std::vector<int> start, neighbours;
  MeshAdjacency(*mesh, &start, &neighbours);
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, nv + 1, &adjacency_start_));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(context_, neighbours.size(), &adjacency_));
  HOLOCAP_RETURN_IF_ERROR(adjacency_start_.Write(context_, std::span<const cl_int>(start.data(), start.size())));
  if (!neighbours.empty())
    HOLOCAP_RETURN_IF_ERROR(adjacency_.Write(context_, std::span<const cl_int>(neighbours.data(), neighbours.size())));
  const cl_float zero = 0.0f;
  HOLOCAP_RETURN_IF_ERROR(HOLOCAP_CL(q.enqueueFillBuffer(offsets_a_.get(), zero, 0, sizeof(cl_float) * nv)));
  cl::Buffer<cl_float>* in = &offsets_a_;
  cl::Buffer<cl_float>* out = &offsets_b_;
  for (int it = 0; it < o.smooth_iterations; ++it) {
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(smooth_, targets_.get(), adjacency_start_.get(), adjacency_.get(), n,
                                              o.smooth_weight, in->get(), out->get()));
    HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, smooth_, nv));
    std::swap(in, out);
  }
  if (o.smooth_iterations == 0) {  // the targets themselves
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(smooth_, targets_.get(), adjacency_start_.get(), adjacency_.get(), n,
                                              0.0f, in->get(), out->get()));
    HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, smooth_, nv));
    std::swap(in, out);
  }
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(apply_, vertices_.get(), normals_.get(), in->get(), n, o.range_m));
  HOLOCAP_RETURN_IF_ERROR(cl::EnqueueRange(context_, apply_, nv));
  HOLOCAP_RETURN_IF_ERROR(vertices_.Read(context_, std::span<cl_float4>(v4.data(), nv)));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_float2> targets, targets_.Download(context_));
  double sum = 0, top = 0;
  for (size_t i = 0; i < nv; ++i) {
    const Eigen::Vector3f moved(v4[i].s[0], v4[i].s[1], v4[i].s[2]);
    const double d = (moved - mesh->vertices[i]).norm();
    sum += d;
    top = std::max(top, d);
    mesh->vertices[i] = moved;
    local.targets += targets[i].s[1] > 0.0f;
  }
  local.mean_offset_m = sum / static_cast<double>(nv);
  local.max_offset_m = top;
  local.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  if (report != nullptr) *report = local;
  return OkStatus();
}

Result<std::vector<cl_float2>> PhotometricRefiner::DownloadTargets() const {
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl_float2> all, targets_.Download(context_));
  all.resize(std::min(all.size(), num_vertices_));
  return all;
}

}  // namespace holocap::atlas
