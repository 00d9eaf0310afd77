// Device backend launches (solver/kernels/non_rigid_device.cl). See solver/non_rigid_device.h.
//
// Read-backs: none inside the LM loop. After the last enqueued iteration the host reads the LM
// state (16 reals), the per-iteration records (8 reals each), the start energies and the node
// rotations/translations. The loop always enqueues options.max_iterations iterations; once the
// device sets its stop flag every later kernel returns at its first line.
//
// Uploads: NonRigidDevice::Create writes the key surface, skinning, graph and structure once;
// Prepare() (every Solve/Assemble) writes only per-frame data with blocking writes before the
// first launch.
#include "solver/non_rigid_device.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstring>
#include <numeric>

#include "core/cl/real_buffer.h"
#include "core/cl/buffer.h"
#include "core/cl/cl_status.h"
#include "core/cl/kernel_args.h"

namespace holocap::solver {
namespace {

// nr_assemble's work-group when NonRigidOptions::assemble_group is 0 (see there), halved while the
// device allows less.
int DefaultAssembleGroup(const cl::Context& ctx) {
  int group = ctx.info().type == "CPU" ? 16 : 64;
  while (group > 1 && static_cast<size_t>(group) > ctx.info().max_work_group_size) group /= 2;
  return group;
}
constexpr int kReduceGroup = 256;   // NR_REDUCE
constexpr int kGroup = 64;          // 1-D launches
constexpr int kLmSize = 16, kStStride = 10;  // LM_SIZE, ST_STRIDE
constexpr int kVmStride = 14, kCoStride = 6;  // VM_STRIDE, CO_STRIDE
constexpr int kLmMu = 1, kLmTermination = 5, kLmIterations = 6;  // LM_* in the kernel file

struct NrParams {
  cl_float data_weight, corr_tau, reg_tau, min_depth_m, gate2, normal_gate, rel_tol, initial_mu;
  cl_int slack_um, splat_r, num_vertices, num_edges, num_nodes, num_corr, max_rejections, hull_views;
  cl_float hull_weight, hull_step, hull_margin, hull_inv_ramp;
  cl_float color_weight, color_tau;
  cl_int pad1, pad2;
};
static_assert(sizeof(NrParams) == 96, "must match NrParams in non_rigid_device.cl");

using cl::RealBuffer;  // core/cl/real_buffer.h

template <class T>
Result<cl::Buffer<T>> Upload(const cl::Context& ctx, const std::vector<T>& v) {
  HOLOCAP_ASSIGN_OR_RETURN(cl::Buffer<T> b, cl::Buffer<T>::Create(ctx, std::max<size_t>(1, v.size())));
  if (!v.empty()) HOLOCAP_RETURN_IF_ERROR(b.Write(ctx, v));
  return b;
}

std::vector<float> Rows34(const Transform& t) {
  std::vector<float> m(12);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m[r * 4 + c] = static_cast<float>(t.linear()(r, c));
    m[r * 4 + 3] = static_cast<float>(t.translation()(r));
  }
  return m;
}

struct Kernels {
  ::cl::Kernel warp, splat, data_view, data_fixed, corr, edges, reduce_cost, assemble, damping, precond;
  ::cl::Kernel pcg_init, pcg_precond, pcg_dot, pcg_spmv, pcg_update_x, pcg_update_p, pcg_fused;
  ::cl::Kernel predict, candidate, lm_init, lm_decide, commit;
  ::cl::Kernel hull;
  bool fp64 = false;
};

Result<Kernels> GetKernels(cl::ProgramRegistry& registry) {
  Kernels k;
  k.fp64 = registry.context().info().fp64;
  const cl::BuildOptions o;
  const char* p = "non_rigid_device";
  HOLOCAP_ASSIGN_OR_RETURN(k.warp, registry.GetKernel(p, "nr_warp", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.splat, registry.GetKernel(p, "nr_splat", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.data_view, registry.GetKernel(p, "nr_data_view", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.data_fixed, registry.GetKernel(p, "nr_data_fixed", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.corr, registry.GetKernel(p, "nr_corr", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.edges, registry.GetKernel(p, "nr_edges", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.reduce_cost, registry.GetKernel(p, "nr_reduce_cost", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.assemble, registry.GetKernel(p, "nr_assemble", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.damping, registry.GetKernel(p, "nr_damping", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.precond, registry.GetKernel(p, "nr_precond", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.pcg_init, registry.GetKernel(p, "pcg_init", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.pcg_precond, registry.GetKernel(p, "pcg_precond", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.pcg_dot, registry.GetKernel(p, "pcg_dot", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.pcg_spmv, registry.GetKernel(p, "pcg_spmv", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.pcg_update_x, registry.GetKernel(p, "pcg_update_x", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.pcg_update_p, registry.GetKernel(p, "pcg_update_p", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.pcg_fused, registry.GetKernel(p, "pcg_fused", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.predict, registry.GetKernel(p, "nr_predict", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.candidate, registry.GetKernel(p, "nr_candidate", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.lm_init, registry.GetKernel(p, "nr_lm_init", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.lm_decide, registry.GetKernel(p, "nr_lm_decide", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.commit, registry.GetKernel(p, "nr_commit", o));
  HOLOCAP_ASSIGN_OR_RETURN(k.hull, registry.GetKernel(p, "nr_hull", o));
  return k;
}

struct NodeState {
  cl::Buffer<cl_float> rotations;       // #N × 9, row-major
  cl::Buffer<cl::Float4> translations;  // #N
};
struct EvalSet {
  cl::Buffer<cl::Float4> warped, warped_n, arms;
  cl::Buffer<cl_float> vmet, edge_out;
};
struct ViewBuffers {
  const fusion::ViewLevel* level = nullptr;
  cl::Buffer<cl_float> depth_T_world, world_T_depth;
  cl::Buffer<cl_int> zbuf;
};

Status CreateNodeState(const cl::Context& ctx, int n, NodeState* s) {
  HOLOCAP_ASSIGN_OR_RETURN(s->rotations, cl::Buffer<cl_float>::Create(ctx, 9 * n));
  HOLOCAP_ASSIGN_OR_RETURN(s->translations, cl::Buffer<cl::Float4>::Create(ctx, n));
  return OkStatus();
}
Status CreateEvalSet(const cl::Context& ctx, int nv, int ne, EvalSet* s) {
  HOLOCAP_ASSIGN_OR_RETURN(s->warped, cl::Buffer<cl::Float4>::Create(ctx, nv));
  HOLOCAP_ASSIGN_OR_RETURN(s->warped_n, cl::Buffer<cl::Float4>::Create(ctx, nv));
  HOLOCAP_ASSIGN_OR_RETURN(s->arms, cl::Buffer<cl::Float4>::Create(ctx, 4 * nv));
  HOLOCAP_ASSIGN_OR_RETURN(s->vmet, cl::Buffer<cl_float>::Create(ctx, kVmStride * static_cast<size_t>(nv)));
  HOLOCAP_ASSIGN_OR_RETURN(s->edge_out, cl::Buffer<cl_float>::Create(ctx, 8 * static_cast<size_t>(std::max(1, ne))));
  return OkStatus();
}

// Writes `v` (possibly shorter than the buffer) into a buffer grown for it (cl::GrowBuffer).
template <class T>
Status ReserveAndWrite(const cl::Context& ctx, const std::vector<T>& v, cl::Buffer<T>* b) {
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, v.size(), b));
  if (v.empty()) return OkStatus();
  return b->Write(ctx, v);
}
// A RealBuffer holding at least `count` reals, reporting exactly `count` on Read.
Status ReserveReal(const cl::Context& ctx, size_t count, bool fp64, RealBuffer* b) {
  if (b->buffer.count() >= count && b->fp64 == fp64) {
    b->count = count;
    return OkStatus();
  }
  HOLOCAP_ASSIGN_OR_RETURN(*b, RealBuffer::Create(ctx, count, fp64));
  return OkStatus();
}

Status WriteWarp(const cl::Context& ctx, const fusion::WarpField& warp, const NodeState& s) {
  std::vector<float> rot(9 * warp.num_nodes());
  std::vector<cl::Float4> trans(warp.num_nodes());
  for (int k = 0; k < warp.num_nodes(); ++k) {
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) rot[9 * k + 3 * i + j] = warp.node_rotations[k](i, j);
    const Eigen::Vector3f& t = warp.node_translations[k];
    trans[k] = {t.x(), t.y(), t.z(), 0.0f};
  }
  HOLOCAP_RETURN_IF_ERROR(s.rotations.Write(ctx, rot));
  return s.translations.Write(ctx, trans);
}

Status ReadWarp(const cl::Context& ctx, const NodeState& s, fusion::WarpField* warp) {
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<float> rot, s.rotations.Download(ctx));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<cl::Float4> trans, s.translations.Download(ctx));
  for (int k = 0; k < warp->num_nodes(); ++k) {
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) warp->node_rotations[k](i, j) = rot[9 * k + 3 * i + j];
    warp->node_translations[k] = Eigen::Vector3f(trans[k].x, trans[k].y, trans[k].z);
  }
  return OkStatus();
}

}  // namespace

// Everything the device keeps: static (Create) and per-frame (Prepare) buffers.
struct NonRigidDevice::State {
  cl::ProgramRegistry* registry = nullptr;
  const cl::Context* ctx = nullptr;
  Kernels k;
  NrParams params{};
  int num_nodes = 0, num_vertices = 0, num_edges = 0, num_blocks = 0, pcg_iterations = 0, max_iterations = 0;
  int pcg_fused_max_nodes = 0;
  int assemble_group = 64;
  bool fixed = false;  // this solve's data term uses the fixed pairs
  const DeviceHullFields* hull = nullptr;  // this solve's E_hull images (null: no E_hull)
  // Static: key surface, skinning, graph, structure.
  cl::Buffer<cl::Float4> key_vertex, key_normal, node_pos;
  cl::Buffer<cl_float> key_intensity;  // #V luminances for E_color (zeros when the key has none)
  bool has_intensity = false;
  cl::Buffer<cl_int> skin_nodes;
  cl::Buffer<cl_float> skin_weights;
  cl::Buffer<cl_int> edge_source, edge_target;
  cl::Buffer<cl_int> block_row, block_col, vertex_offsets, vertex_entries, edge_offsets, edge_entries, row_offsets;
  cl::Buffer<cl_int2> row_entries;
  NodeState cur, cand;
  EvalSet cur_set, cand_set;
  cl::Buffer<cl_float> jtj, jtr, damping, precond, x, r, z, p, q;
  RealBuffer costs, lm;
  // Per frame.
  cl::Buffer<cl_float> edge_weight, global_rt;
  cl::Buffer<cl_int> corr_offsets, data_offsets;
  cl::Buffer<cl::Float4> corr_targets, data_points, data_normals;
  std::vector<ViewBuffers> views;
  size_t active_views = 0;
  RealBuffer scal, stats;
};

namespace {

using State = NonRigidDevice::State;

// The structure buffers and the normal-equation / PCG work buffers.
Status UploadStructure(const cl::Context& ctx, const BlockSparseStructure& s, State* d) {
  HOLOCAP_ASSIGN_OR_RETURN(d->block_row, Upload(ctx, s.block_row));
  HOLOCAP_ASSIGN_OR_RETURN(d->block_col, Upload(ctx, s.block_col));
  HOLOCAP_ASSIGN_OR_RETURN(d->vertex_offsets, Upload(ctx, s.vertex_offsets));
  HOLOCAP_ASSIGN_OR_RETURN(d->vertex_entries, Upload(ctx, s.vertex_entries));
  HOLOCAP_ASSIGN_OR_RETURN(d->edge_offsets, Upload(ctx, s.edge_offsets));
  HOLOCAP_ASSIGN_OR_RETURN(d->edge_entries, Upload(ctx, s.edge_entries));
  HOLOCAP_ASSIGN_OR_RETURN(d->row_offsets, Upload(ctx, s.row_offsets));
  std::vector<cl_int2> rows(s.row_entries.size());
  for (size_t i = 0; i < rows.size(); ++i) rows[i] = {{s.row_entries[i].first, s.row_entries[i].second}};
  HOLOCAP_ASSIGN_OR_RETURN(d->row_entries, Upload(ctx, rows));
  d->num_nodes = s.num_nodes;
  d->num_blocks = s.num_blocks();
  const size_t n6 = 6 * static_cast<size_t>(s.num_nodes);
  HOLOCAP_ASSIGN_OR_RETURN(d->jtj, cl::Buffer<cl_float>::Create(ctx, 36 * static_cast<size_t>(std::max(1, s.num_blocks()))));
  HOLOCAP_ASSIGN_OR_RETURN(d->jtr, cl::Buffer<cl_float>::Create(ctx, std::max<size_t>(1, n6)));
  HOLOCAP_ASSIGN_OR_RETURN(d->damping, cl::Buffer<cl_float>::Create(ctx, 6));
  HOLOCAP_ASSIGN_OR_RETURN(d->precond, cl::Buffer<cl_float>::Create(ctx, std::max<size_t>(1, 6 * n6)));
  for (cl::Buffer<cl_float>* b : {&d->x, &d->r, &d->z, &d->p, &d->q}) {
    HOLOCAP_ASSIGN_OR_RETURN(*b, cl::Buffer<cl_float>::Create(ctx, std::max<size_t>(1, n6)));
  }
  return OkStatus();
}

// The static half: key surface, skinning, graph, structure and the work buffers.
Status CreateStatic(const NonRigidProblem& problem, const BlockSparseStructure& structure, State* d) {
  const cl::Context& ctx = *d->ctx;
  const fusion::DeformationGraph& graph = *problem.graph;
  d->num_vertices = static_cast<int>(problem.vertices.size());
  d->num_edges = structure.num_edges();
  HOLOCAP_RETURN_IF_ERROR(UploadStructure(ctx, structure, d));
  std::vector<cl::Float4> kv(d->num_vertices), kn(d->num_vertices), np(graph.num_nodes());
  std::vector<cl_int> sn(4 * static_cast<size_t>(d->num_vertices));
  std::vector<cl_float> sw(4 * static_cast<size_t>(d->num_vertices));
  for (int v = 0; v < d->num_vertices; ++v) {
    const Eigen::Vector3f& p = problem.vertices[v];
    const Eigen::Vector3f& n = problem.normals[v];
    kv[v] = {p.x(), p.y(), p.z(), 1.0f};
    kn[v] = {n.x(), n.y(), n.z(), 0.0f};
    for (int s = 0; s < 4; ++s) {
      sn[4 * v + s] = graph.vertex_nodes[v][s];
      sw[4 * v + s] = graph.vertex_nodes[v][s] >= 0 ? graph.vertex_weights[v][s] : 0.0f;
    }
  }
  for (int k = 0; k < graph.num_nodes(); ++k) {
    const Eigen::Vector3f& g = graph.node_positions[k];
    np[k] = {g.x(), g.y(), g.z(), 1.0f};
  }
  HOLOCAP_ASSIGN_OR_RETURN(d->key_vertex, Upload(ctx, kv));
  d->has_intensity = problem.intensities.size() == problem.vertices.size();
  HOLOCAP_ASSIGN_OR_RETURN(d->key_intensity,
                           Upload(ctx, d->has_intensity ? problem.intensities : std::vector<float>(d->num_vertices, 0.0f)));
  HOLOCAP_ASSIGN_OR_RETURN(d->key_normal, Upload(ctx, kn));
  HOLOCAP_ASSIGN_OR_RETURN(d->node_pos, Upload(ctx, np));
  HOLOCAP_ASSIGN_OR_RETURN(d->skin_nodes, Upload(ctx, sn));
  HOLOCAP_ASSIGN_OR_RETURN(d->skin_weights, Upload(ctx, sw));
  HOLOCAP_ASSIGN_OR_RETURN(d->edge_source, Upload(ctx, structure.edge_source));
  HOLOCAP_ASSIGN_OR_RETURN(d->edge_target, Upload(ctx, structure.edge_target));
  HOLOCAP_ASSIGN_OR_RETURN(d->edge_weight, cl::Buffer<cl_float>::Create(ctx, std::max(1, d->num_edges)));
  HOLOCAP_ASSIGN_OR_RETURN(d->global_rt, cl::Buffer<cl_float>::Create(ctx, 12));
  HOLOCAP_ASSIGN_OR_RETURN(d->corr_offsets, cl::Buffer<cl_int>::Create(ctx, d->num_vertices + 1));
  HOLOCAP_ASSIGN_OR_RETURN(d->data_offsets, cl::Buffer<cl_int>::Create(ctx, d->num_vertices + 1));
  HOLOCAP_RETURN_IF_ERROR(CreateNodeState(ctx, graph.num_nodes(), &d->cur));
  HOLOCAP_RETURN_IF_ERROR(CreateNodeState(ctx, graph.num_nodes(), &d->cand));
  HOLOCAP_RETURN_IF_ERROR(CreateEvalSet(ctx, d->num_vertices, d->num_edges, &d->cur_set));
  HOLOCAP_RETURN_IF_ERROR(CreateEvalSet(ctx, d->num_vertices, d->num_edges, &d->cand_set));
  HOLOCAP_ASSIGN_OR_RETURN(d->costs, RealBuffer::Create(ctx, 2 * kCoStride, d->k.fp64));
  HOLOCAP_ASSIGN_OR_RETURN(d->lm, RealBuffer::Create(ctx, kLmSize, d->k.fp64));
  return OkStatus();
}

// The per-frame half: edge weights, correspondences (CSR by vertex; target.w = λ_c·confidence),
// fixed data pairs (CSR by vertex, view order kept) or the views' poses and z-buffers, the start
// warp, the LM scalars and the parameters.
Status Prepare(const NonRigidProblem& problem, const fusion::DeviceViews* views,
               const std::vector<DataPair>* fixed_data, const fusion::WarpField& warp, const DeviceHullFields* hull,
               State* d) {
  const cl::Context& ctx = *d->ctx;
  const NonRigidOptions& o = problem.options;
  if (problem.graph == nullptr || static_cast<int>(problem.vertices.size()) != d->num_vertices ||
      problem.graph->num_nodes() != d->num_nodes || warp.num_nodes() != d->num_nodes)
    return InvalidArgumentError(fmt::format("NonRigidDevice: the problem has {} vertices and a {}-node graph and the "
                                            "warp {} nodes, but the device was created for {} vertices and {} nodes; "
                                            "create one NonRigidDevice per key mesh and graph",
                                            problem.vertices.size(), problem.graph ? problem.graph->num_nodes() : 0,
                                            warp.num_nodes(), d->num_vertices, d->num_nodes));
  if (static_cast<int>(problem.edge_weights.size()) != d->num_edges)
    return InvalidArgumentError(fmt::format("NonRigidDevice: problem.edge_weights has {} entries for {} directed edges; "
                                            "fill it with RegularizerEdgeWeights", problem.edge_weights.size(), d->num_edges));
  if (fixed_data == nullptr && views == nullptr)
    return InvalidArgumentError("NonRigidDevice: pass the views, or fixed data pairs");
  d->pcg_iterations = o.pcg_iterations;
  d->pcg_fused_max_nodes = o.pcg_fused_max_nodes;
  d->assemble_group = o.assemble_group > 0 ? o.assemble_group : DefaultAssembleGroup(*d->ctx);
  d->max_iterations = o.max_iterations;
  d->fixed = fixed_data != nullptr;

  std::vector<float> ew(d->num_edges);
  for (int e = 0; e < d->num_edges; ++e) ew[e] = o.reg_weight * problem.edge_weights[e];
  if (!ew.empty()) HOLOCAP_RETURN_IF_ERROR(d->edge_weight.Write(ctx, ew));

  std::vector<cl_int> offsets(d->num_vertices + 1, 0);
  std::vector<const Correspondence*> used;
  if (o.corr_weight > 0)
    for (const Correspondence& c : problem.correspondences)
      if (c.confidence > 0) used.push_back(&c);
  std::stable_sort(used.begin(), used.end(), [](const Correspondence* a, const Correspondence* b) { return a->vertex < b->vertex; });
  std::vector<cl::Float4> targets;
  targets.reserve(used.size());
  for (const Correspondence* c : used) {
    ++offsets[c->vertex + 1];
    targets.push_back({c->target.x(), c->target.y(), c->target.z(), o.corr_weight * c->confidence});
  }
  std::partial_sum(offsets.begin(), offsets.end(), offsets.begin());
  HOLOCAP_RETURN_IF_ERROR(d->corr_offsets.Write(ctx, offsets));
  HOLOCAP_RETURN_IF_ERROR(ReserveAndWrite(ctx, targets, &d->corr_targets));
  HOLOCAP_RETURN_IF_ERROR(d->global_rt.Write(ctx, Rows34(warp.global)));

  if (d->fixed) {
    std::vector<cl_int> doff(d->num_vertices + 1, 0);
    for (const DataPair& pr : *fixed_data) {
      if (pr.vertex < 0 || pr.vertex >= d->num_vertices || !pr.point.allFinite() || !pr.normal.allFinite())
        return InvalidArgumentError(fmt::format("NonRigidDevice: a fixed data pair names vertex {} (must be in [0, {})) "
                                                "or has a non-finite point/normal", pr.vertex, d->num_vertices));
      ++doff[pr.vertex + 1];
    }
    std::partial_sum(doff.begin(), doff.end(), doff.begin());
    std::vector<cl::Float4> pts(fixed_data->size()), nrm(fixed_data->size());
    std::vector<cl_int> fill(doff.begin(), doff.end() - 1);
    for (const DataPair& pr : *fixed_data) {  // stable: each vertex keeps the pairs' (view) order
      const int at = fill[pr.vertex]++;
      pts[at] = {static_cast<float>(pr.point.x()), static_cast<float>(pr.point.y()), static_cast<float>(pr.point.z()), 0.0f};
      nrm[at] = {static_cast<float>(pr.normal.x()), static_cast<float>(pr.normal.y()), static_cast<float>(pr.normal.z()), 0.0f};
    }
    HOLOCAP_RETURN_IF_ERROR(d->data_offsets.Write(ctx, doff));
    HOLOCAP_RETURN_IF_ERROR(ReserveAndWrite(ctx, pts, &d->data_points));
    HOLOCAP_RETURN_IF_ERROR(ReserveAndWrite(ctx, nrm, &d->data_normals));
    d->active_views = 0;
  } else {
    if (d->views.size() < views->views.size()) d->views.resize(views->views.size());
    for (size_t i = 0; i < views->views.size(); ++i) {
      const fusion::DeviceView& view = views->views[i];
      ViewBuffers& vb = d->views[i];
      vb.level = &view.levels[o.data_level];
      HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, 12, &vb.depth_T_world));
      HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, 12, &vb.world_T_depth));
      HOLOCAP_RETURN_IF_ERROR(vb.depth_T_world.Write(ctx, Rows34(view.world_T_depth.inverse())));
      HOLOCAP_RETURN_IF_ERROR(vb.world_T_depth.Write(ctx, Rows34(view.world_T_depth)));
      HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, static_cast<size_t>(vb.level->width) * vb.level->height, &vb.zbuf));
    }
    d->active_views = views->views.size();
  }
  HOLOCAP_RETURN_IF_ERROR(WriteWarp(ctx, warp, d->cur));
  // Every kernel's first line tests lm's stop flag, which the last solve may have left set: clear
  // the LM state before the start evaluation (nr_lm_init then fills it).
  HOLOCAP_RETURN_IF_ERROR(d->lm.Write(ctx, std::vector<double>(kLmSize, 0.0)));
  HOLOCAP_RETURN_IF_ERROR(ReserveReal(ctx, 2 * static_cast<size_t>(o.pcg_iterations + 1), d->k.fp64, &d->scal));
  HOLOCAP_RETURN_IF_ERROR(
      ReserveReal(ctx, kStStride * static_cast<size_t>(std::max(1, o.max_iterations)), d->k.fp64, &d->stats));

  NrParams& p = d->params;
  p.data_weight = o.data_weight;
  p.corr_tau = o.corr_tau_m;
  p.reg_tau = o.reg_tau_m;
  p.min_depth_m = o.min_camera_depth_m;
  p.gate2 = o.distance_gate_m * o.distance_gate_m;
  p.normal_gate = o.normal_gate;
  p.rel_tol = static_cast<float>(o.relative_decrease_tol);
  p.initial_mu = static_cast<float>(o.initial_mu);
  p.slack_um = static_cast<int>(o.visibility_slack_m * 1.0e6f);
  p.splat_r = o.zbuffer_splat_radius_px;
  p.num_vertices = d->num_vertices;
  p.num_edges = d->num_edges;
  p.num_nodes = d->num_nodes;
  p.num_corr = static_cast<int>(used.size());
  p.max_rejections = o.max_consecutive_rejections;
  d->hull = o.hull_weight > 0 && hull != nullptr && hull->num_views > 0 ? hull : nullptr;
  p.hull_views = d->hull != nullptr ? d->hull->num_views : 0;
  p.hull_weight = o.hull_weight;
  p.hull_step = o.hull_step_m;
  p.hull_margin = o.hull_carve_margin_m;
  p.hull_inv_ramp = 1.0f / o.hull_carve_ramp_m;
  p.color_weight = d->has_intensity ? o.color_weight : 0.0f;
  p.color_tau = o.color_tau;
  return OkStatus();
}

size_t RoundUp(size_t n, size_t group) { return std::max<size_t>(group, (n + group - 1) / group * group); }

Status Launch(const cl::Context& ctx, ::cl::Kernel& k, size_t items, size_t group = kGroup) {
  return HOLOCAP_CL(ctx.queue().enqueueNDRangeKernel(k, ::cl::NullRange, ::cl::NDRange(RoundUp(items, group)),
                                                     ::cl::NDRange(group)));
}

// evaluate(state) into `set`, energies into costs slot `slot`.
Status EnqueueEvaluate(State& d, const NodeState& s, const EvalSet& set, int slot) {
  Kernels& k = d.k;
  const cl::Context& ctx = *d.ctx;
  const NrParams& p = d.params;
  const ::cl::Buffer& lm = d.lm.buffer.get();
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.warp, d.key_vertex.get(), d.key_normal.get(), d.skin_nodes.get(),
                                            d.skin_weights.get(), d.node_pos.get(), s.rotations.get(),
                                            s.translations.get(), d.global_rt.get(), set.warped.get(), set.warped_n.get(),
                                            set.arms.get(), set.vmet.get(), lm, p));
  HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.warp, d.num_vertices));
  if (d.fixed) {
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.data_fixed, set.warped.get(), set.vmet.get(), d.data_offsets.get(),
                                              d.data_points.get(), d.data_normals.get(), d.global_rt.get(), lm, p));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.data_fixed, d.num_vertices));
  }
  for (size_t i = 0; i < d.active_views; ++i) {
    ViewBuffers& vb = d.views[i];
    HOLOCAP_RETURN_IF_ERROR(vb.zbuf.Fill(ctx, INT_MAX));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.splat, set.warped.get(), vb.level->camera_buffer.get(),
                                              vb.depth_T_world.get(), vb.zbuf.get(), lm, p));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.splat, d.num_vertices));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.data_view, set.warped.get(), set.warped_n.get(), set.vmet.get(),
                                              vb.level->camera_buffer.get(), vb.depth_T_world.get(),
                                              vb.world_T_depth.get(), vb.zbuf.get(), vb.level->vertex.get(),
                                              vb.level->normal.get(), d.global_rt.get(), d.key_intensity.get(),
                                              vb.level->intensity.get(), vb.level->gradient.get(), lm, p));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.data_view, d.num_vertices));
  }
  if (d.hull != nullptr) {
    const DeviceHullFields& h = *d.hull;
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.hull, set.warped.get(), set.vmet.get(), h.texels.get(), h.info.get(),
                                              h.cameras.get(), h.depth_T_world.get(), d.global_rt.get(), lm, p));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.hull, d.num_vertices));
  }
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.corr, set.warped.get(), set.vmet.get(), d.corr_offsets.get(),
                                            d.corr_targets.get(), d.global_rt.get(), lm, p));
  HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.corr, d.num_vertices));
  if (d.num_edges > 0) {
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.edges, d.node_pos.get(), s.rotations.get(), s.translations.get(),
                                              d.edge_source.get(), d.edge_target.get(), d.edge_weight.get(),
                                              set.edge_out.get(), lm, p));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.edges, d.num_edges));
  }
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.reduce_cost, set.vmet.get(), set.edge_out.get(), d.costs.buffer.get(),
                                            static_cast<cl_int>(slot), lm, p));
  return Launch(ctx, k.reduce_cost, kReduceGroup, kReduceGroup);
}

Status EnqueueAssemble(State& d) {
  Kernels& k = d.k;
  const int group = d.assemble_group;
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.assemble, d.block_row.get(), d.block_col.get(), d.vertex_offsets.get(),
                                            d.vertex_entries.get(), d.edge_offsets.get(), d.edge_entries.get(),
                                            d.skin_weights.get(), d.cur_set.arms.get(), d.cur_set.vmet.get(),
                                            d.cur_set.edge_out.get(), d.jtj.get(), d.jtr.get(), d.lm.buffer.get(),
                                            d.params, ::cl::Local(sizeof(cl_float) * 42 * group)));
  return HOLOCAP_CL(d.ctx->queue().enqueueNDRangeKernel(
      k.assemble, ::cl::NullRange, ::cl::NDRange(static_cast<size_t>(d.num_blocks) * group), ::cl::NDRange(group)));
}

// D, preconditioner and `iterations` PCG iterations on the current jtj/jtr: the step in d.x.
Status EnqueueSolve(State& d, int iterations) {
  Kernels& k = d.k;
  const cl::Context& ctx = *d.ctx;
  const ::cl::Buffer& lm = d.lm.buffer.get();
  const cl_int n6 = 6 * d.num_nodes, nn = d.num_nodes;
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.damping, d.jtj.get(), d.damping.get(), lm, d.params));
  HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.damping, kReduceGroup, kReduceGroup));
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.precond, d.jtj.get(), d.damping.get(), d.precond.get(), lm, d.params));
  HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.precond, nn));
  if (d.num_nodes <= d.pcg_fused_max_nodes) {  // the whole loop in one launch
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.pcg_fused, d.jtj.get(), d.row_offsets.get(), d.row_entries.get(),
                                              d.damping.get(), d.precond.get(), d.jtr.get(), d.x.get(), d.r.get(),
                                              d.z.get(), d.p.get(), d.q.get(), d.scal.buffer.get(), lm, nn,
                                              static_cast<cl_int>(iterations)));
    return Launch(ctx, k.pcg_fused, kReduceGroup, kReduceGroup);
  }
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.pcg_init, d.jtr.get(), d.x.get(), d.r.get(), lm, n6));
  HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.pcg_init, n6));
  auto precond = [&]() {
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.pcg_precond, d.precond.get(), d.r.get(), d.z.get(), lm, nn));
    return Launch(ctx, k.pcg_precond, nn);
  };
  auto dot = [&](const cl::Buffer<cl_float>& a, const cl::Buffer<cl_float>& b, int slot) {
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.pcg_dot, a.get(), b.get(), d.scal.buffer.get(), static_cast<cl_int>(slot), lm, n6));
    return Launch(ctx, k.pcg_dot, kReduceGroup, kReduceGroup);
  };
  auto update_p = [&](int it) {
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.pcg_update_p, d.p.get(), d.z.get(), d.scal.buffer.get(),
                                              static_cast<cl_int>(it), lm, n6));
    return Launch(ctx, k.pcg_update_p, n6);
  };
  HOLOCAP_RETURN_IF_ERROR(precond());
  HOLOCAP_RETURN_IF_ERROR(dot(d.r, d.z, 0));
  HOLOCAP_RETURN_IF_ERROR(update_p(-1));
  for (int it = 0; it < iterations; ++it) {
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.pcg_spmv, d.jtj.get(), d.row_offsets.get(), d.row_entries.get(),
                                              d.damping.get(), d.p.get(), d.q.get(), lm, nn));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.pcg_spmv, nn));
    HOLOCAP_RETURN_IF_ERROR(dot(d.p, d.q, 2 * it + 1));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.pcg_update_x, d.x.get(), d.r.get(), d.p.get(), d.q.get(),
                                              d.scal.buffer.get(), static_cast<cl_int>(it), lm, n6));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.pcg_update_x, n6));
    if (it + 1 == iterations) break;  // the last direction update is not needed
    HOLOCAP_RETURN_IF_ERROR(precond());
    HOLOCAP_RETURN_IF_ERROR(dot(d.r, d.z, 2 * it + 2));
    HOLOCAP_RETURN_IF_ERROR(update_p(it));
  }
  return OkStatus();
}

TermEnergies Energies(const std::vector<double>& c, int slot) {
  TermEnergies e;
  e.data = c[kCoStride * slot];
  e.corr = c[kCoStride * slot + 1];
  e.reg = c[kCoStride * slot + 2];
  e.hull = c[kCoStride * slot + 4];
  e.color = c[kCoStride * slot + 5];
  e.total = (((e.data + e.corr) + e.reg) + e.hull) + e.color;
  e.data_residuals = static_cast<int>(c[kCoStride * slot + 3]);
  return e;
}

}  // namespace

NonRigidDevice::NonRigidDevice(std::unique_ptr<State> state) : state_(std::move(state)) {}
NonRigidDevice::~NonRigidDevice() = default;

Result<std::unique_ptr<NonRigidDevice>> NonRigidDevice::Create(cl::ProgramRegistry& registry,
                                                               const NonRigidProblem& problem,
                                                               const BlockSparseStructure& structure) {
  if (problem.graph == nullptr || problem.vertices.empty() || problem.graph->num_nodes() == 0 ||
      problem.normals.size() != problem.vertices.size() ||
      problem.graph->num_vertices() != static_cast<int>(problem.vertices.size()) ||
      structure.num_nodes != problem.graph->num_nodes())
    return InvalidArgumentError("NonRigidDevice::Create: the problem needs a graph with nodes, its key vertices and "
                                "normals (#V equal to the graph's skinned vertices) and the graph's BlockSparseStructure");
  auto d = std::make_unique<State>();
  d->registry = &registry;
  d->ctx = &registry.context();
  HOLOCAP_ASSIGN_OR_RETURN(d->k, GetKernels(registry));
  HOLOCAP_RETURN_IF_ERROR(CreateStatic(problem, structure, d.get()));
  return std::unique_ptr<NonRigidDevice>(new NonRigidDevice(std::move(d)));
}

Status NonRigidDevice::Solve(const NonRigidProblem& problem, const fusion::DeviceViews* views,
                             const std::vector<DataPair>* fixed_data, fusion::WarpField* warp, SolveReport* report,
                             const DeviceHullFields* hull) {
  if (warp == nullptr || report == nullptr) return InvalidArgumentError("NonRigidDevice::Solve: null warp or report");
  State& d = *state_;
  Kernels& k = d.k;
  const cl::Context& ctx = *d.ctx;
  HOLOCAP_RETURN_IF_ERROR(Prepare(problem, views, fixed_data, *warp, hull, &d));
  const ::cl::Buffer& lm = d.lm.buffer.get();
  // Start: evaluate, then the LM state on the device.
  HOLOCAP_RETURN_IF_ERROR(EnqueueEvaluate(d, d.cur, d.cur_set, 0));
  HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.lm_init, d.costs.buffer.get(), lm, d.params));
  HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.lm_init, 1, 1));
  const int n6 = 6 * d.num_nodes;
  const size_t commit_items = std::max({d.num_nodes, d.num_vertices, d.num_edges});
  for (int it = 0; it < d.max_iterations; ++it) {
    HOLOCAP_RETURN_IF_ERROR(EnqueueAssemble(d));
    HOLOCAP_RETURN_IF_ERROR(EnqueueSolve(d, d.pcg_iterations));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.predict, d.jtr.get(), d.x.get(), d.r.get(), d.damping.get(), lm, n6));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.predict, kReduceGroup, kReduceGroup));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.candidate, d.cur.rotations.get(), d.cur.translations.get(), d.x.get(),
                                              d.cand.rotations.get(), d.cand.translations.get(), lm,
                                              static_cast<cl_int>(d.num_nodes)));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.candidate, d.num_nodes));
    HOLOCAP_RETURN_IF_ERROR(EnqueueEvaluate(d, d.cand, d.cand_set, 1));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.lm_decide, d.costs.buffer.get(), lm, d.stats.buffer.get(),
                                              static_cast<cl_int>(it), d.params));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.lm_decide, 1, 1));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(k.commit, lm, d.cand.rotations.get(), d.cand.translations.get(),
                                              d.cand_set.arms.get(), d.cand_set.vmet.get(), d.cand_set.edge_out.get(),
                                              d.cur.rotations.get(), d.cur.translations.get(), d.cur_set.arms.get(),
                                              d.cur_set.vmet.get(), d.cur_set.edge_out.get(), d.params));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, k.commit, commit_items));
  }
  // The only read-backs.
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> state, d.lm.Read(ctx));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> stats, d.stats.Read(ctx));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> costs, d.costs.Read(ctx));
  report->initial = report->final = Energies(costs, 0);
  report->iterations = static_cast<int>(state[kLmIterations]);
  report->next_mu = report->iterations > 0 ? state[kLmMu] : 0.0;
  report->per_iteration.clear();
  for (int it = 0; it < report->iterations; ++it) {
    const double* st = stats.data() + kStStride * it;
    SolveIteration rec;
    rec.energy.data = st[0];
    rec.energy.corr = st[1];
    rec.energy.reg = st[2];
    rec.energy.total = st[3];
    rec.energy.data_residuals = static_cast<int>(st[4]);
    rec.mu = st[5];
    rec.predicted_decrease = st[6];
    rec.accepted = st[7] != 0;
    rec.energy.hull = st[8];
    rec.energy.color = st[9];
    if (rec.accepted) report->final = rec.energy;
    report->per_iteration.push_back(rec);
  }
  report->failure.clear();
  const int term = static_cast<int>(state[kLmTermination]);
  switch (term) {
    case 0: report->termination = SolveTermination::kMaxIterations; break;
    case 1: report->termination = SolveTermination::kConverged; break;
    case 2: report->termination = SolveTermination::kNoProgress; break;
    case 3:
      report->termination = SolveTermination::kFailed;
      report->failure = std::isfinite(report->initial.total) ? "the LM step is not finite"
                                                              : "the cost at the start warp is not finite";
      break;
    default:
      report->termination = SolveTermination::kNotRun;
      report->failure =
          "no data residual: no warped key vertex passes the depth, visibility, distance and normal gates in any view "
          "(no foreground pixels, or invalid/NaN depth) and there are no correspondences";
      break;
  }
  report->converged = report->termination == SolveTermination::kConverged ||
                      report->termination == SolveTermination::kNoProgress;
  if (report->failure.empty()) {
    fusion::WarpField out = *warp;
    HOLOCAP_RETURN_IF_ERROR(ReadWarp(ctx, d.cur, &out));
    bool finite = true;
    for (int n = 0; n < out.num_nodes(); ++n)
      finite = finite && out.node_rotations[n].allFinite() && out.node_translations[n].allFinite();
    if (!finite) {
      report->converged = false;
      report->termination = SolveTermination::kFailed;
      report->failure = "the device returned a non-finite warp";
    } else {
      *warp = out;
    }
  }
  return OkStatus();
}

Result<DeviceNormalEquations> NonRigidDevice::Assemble(const NonRigidProblem& problem,
                                                       const fusion::DeviceViews* views,
                                                       const std::vector<DataPair>* fixed_data,
                                                       const fusion::WarpField& warp,
                                                       const DeviceHullFields* hull) {
  State& d = *state_;
  const cl::Context& ctx = *d.ctx;
  HOLOCAP_RETURN_IF_ERROR(Prepare(problem, views, fixed_data, warp, hull, &d));
  HOLOCAP_RETURN_IF_ERROR(EnqueueEvaluate(d, d.cur, d.cur_set, 0));
  HOLOCAP_RETURN_IF_ERROR(EnqueueAssemble(d));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<float> jtj, d.jtj.Download(ctx));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<float> jtr, d.jtr.Download(ctx));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> costs, d.costs.Read(ctx));
  DeviceNormalEquations out;
  out.jtj.resize(d.num_blocks);
  for (int b = 0; b < d.num_blocks; ++b)
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) out.jtj[b](i, j) = jtj[36 * b + 6 * i + j];
  out.jtr = Eigen::Map<const Eigen::VectorXf>(jtr.data(), 6 * d.num_nodes).cast<double>();
  out.energy = Energies(costs, 0);
  return out;
}

Status BuildDeviceHullFields(cl::ProgramRegistry& registry, const fusion::DeviceViews& views, int level,
                             int radius_px, DeviceHullFields* fields) {
  if (fields == nullptr || level < 0 || level >= fusion::kPyramidLevels || radius_px < 1 || radius_px > 7)
    return InvalidArgumentError(fmt::format("BuildDeviceHullFields: level {} must be in [0, {}), radius_px {} in [1, 7] "
                                            "and fields not null", level, fusion::kPyramidLevels, radius_px));
  const cl::Context& ctx = registry.context();
  const cl::BuildOptions bo;
  const char* prog = "non_rigid_device";
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel indicator, registry.GetKernel(prog, "hull_indicator", bo));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel rows, registry.GetKernel(prog, "hull_box_rows", bo));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel cols, registry.GetKernel(prog, "hull_box_cols", bo));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel pack, registry.GetKernel(prog, "hull_pack", bo));
  HOLOCAP_ASSIGN_OR_RETURN(::cl::Kernel min_line, registry.GetKernel(prog, "hull_min_line", bo));
  std::vector<cl_int4> info;
  std::vector<cl::CameraParams> cams;
  std::vector<cl_float> poses;
  size_t total = 0, largest = 0;
  for (size_t i = 0; i < views.views.size(); ++i) {
    const fusion::ViewLevel& l = views.views[i].levels[level];
    const size_t n = static_cast<size_t>(std::max(0, l.width)) * std::max(0, l.height);
    if (n == 0 || l.vertex.count() < n)
      return InvalidArgumentError(fmt::format("BuildDeviceHullFields: view {} level {} is empty; build the views with "
                                              "fusion::BuildViews", i, level));
    info.push_back({{static_cast<cl_int>(total), l.width, l.height, 0}});
    cams.push_back(l.camera);
    const std::vector<float> m = Rows34(views.views[i].world_T_depth.inverse());
    poses.insert(poses.end(), m.begin(), m.end());
    total += n;
    largest = std::max(largest, n);
  }
  fields->num_views = static_cast<int>(views.views.size());
  if (fields->num_views == 0) return OkStatus();
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, total, &fields->texels));
  HOLOCAP_RETURN_IF_ERROR(ReserveAndWrite(ctx, info, &fields->info));
  HOLOCAP_RETURN_IF_ERROR(ReserveAndWrite(ctx, cams, &fields->cameras));
  HOLOCAP_RETURN_IF_ERROR(ReserveAndWrite(ctx, poses, &fields->depth_T_world));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, largest, &fields->scratch_a));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, largest, &fields->scratch_b));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, largest, &fields->depth_a));
  HOLOCAP_RETURN_IF_ERROR(cl::GrowBuffer(ctx, largest, &fields->depth_b));
  const cl_int r = radius_px;
  float norm = 1.0f;
  for (int i = 0; i < 6; ++i) norm *= static_cast<float>(2 * r + 1);
  for (size_t i = 0; i < views.views.size(); ++i) {
    const fusion::DeviceView& view = views.views[i];
    const fusion::ViewLevel& l = view.levels[level];
    const cl_int w = l.width, h = l.height, n = w * h;
    const bool sil = view.has_silhouette &&
                     view.silhouette.count() >= static_cast<size_t>(view.levels[0].width) * view.levels[0].height;
    // Without a silhouette any buffer stands in for the unused argument.
    const ::cl::Buffer& sil_buffer = sil ? view.silhouette.get() : fields->scratch_b.get();
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(indicator, l.vertex.get(), sil_buffer, cl_int{sil ? 1 : 0}, w, h,
                                              cl_int{view.levels[0].width}, cl_int{1 << level},
                                              fields->scratch_a.get(), fields->depth_a.get()));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, indicator, n));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(min_line, fields->depth_a.get(), fields->depth_b.get(), w, h, cl_int{0}));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, min_line, n));
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(min_line, fields->depth_b.get(), fields->depth_a.get(), w, h, cl_int{1}));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, min_line, n));
    for (int round = 0; round < 3; ++round) {
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(rows, fields->scratch_a.get(), fields->scratch_b.get(), w, h, r));
      HOLOCAP_RETURN_IF_ERROR(Launch(ctx, rows, h));
      HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(cols, fields->scratch_b.get(), fields->scratch_a.get(), w, h, r));
      HOLOCAP_RETURN_IF_ERROR(Launch(ctx, cols, w));
    }
    HOLOCAP_RETURN_IF_ERROR(cl::SetKernelArgs(pack, fields->scratch_a.get(), fields->depth_a.get(), fields->texels.get(),
                                              info[i].s[0], n, norm));
    HOLOCAP_RETURN_IF_ERROR(Launch(ctx, pack, n));
  }
  return OkStatus();
}

Status SolveNonRigidOnDevice(cl::ProgramRegistry& registry, const NonRigidProblem& problem,
                             const BlockSparseStructure& structure, const fusion::DeviceViews& views,
                             fusion::WarpField* warp, SolveReport* report) {
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<NonRigidDevice> device, NonRigidDevice::Create(registry, problem, structure));
  return device->Solve(problem, &views, nullptr, warp, report);
}

Result<DeviceNormalEquations> AssembleNormalEquationsOnDevice(cl::ProgramRegistry& registry,
                                                              const NonRigidProblem& problem,
                                                              const BlockSparseStructure& structure,
                                                              const fusion::DeviceViews& views,
                                                              const fusion::WarpField& warp) {
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<NonRigidDevice> device, NonRigidDevice::Create(registry, problem, structure));
  return device->Assemble(problem, &views, nullptr, warp);
}

Result<Eigen::VectorXd> SolvePcgOnDevice(cl::ProgramRegistry& registry, const BlockSparseStructure& structure,
                                         const std::vector<Matrix6d>& jtj, const Eigen::VectorXd& jtr, double mu,
                                         int iterations, bool fused) {
  if (static_cast<int>(jtj.size()) != structure.num_blocks() || jtr.size() != 6 * structure.num_nodes || iterations < 1)
    return InvalidArgumentError("SolvePcgOnDevice: jtj must have one block per structure block, jtr 6·#N entries, "
                                "and iterations must be >= 1");
  const cl::Context& ctx = registry.context();
  State d;
  d.registry = &registry;
  d.ctx = &ctx;
  HOLOCAP_ASSIGN_OR_RETURN(d.k, GetKernels(registry));
  HOLOCAP_RETURN_IF_ERROR(UploadStructure(ctx, structure, &d));
  d.params.num_nodes = structure.num_nodes;
  d.pcg_fused_max_nodes = fused ? structure.num_nodes : 0;
  HOLOCAP_ASSIGN_OR_RETURN(d.scal, RealBuffer::Create(ctx, 2 * static_cast<size_t>(iterations + 1), d.k.fp64));
  HOLOCAP_ASSIGN_OR_RETURN(d.lm, RealBuffer::Create(ctx, kLmSize, d.k.fp64));
  std::vector<double> lm(kLmSize, 0.0);
  lm[1] = mu;  // LM_MU
  HOLOCAP_RETURN_IF_ERROR(d.lm.Write(ctx, lm));
  std::vector<float> h(36 * jtj.size());
  for (size_t b = 0; b < jtj.size(); ++b)
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) h[36 * b + 6 * i + j] = static_cast<float>(jtj[b](i, j));
  HOLOCAP_RETURN_IF_ERROR(d.jtj.Write(ctx, h));
  std::vector<float> g(jtr.data(), jtr.data() + jtr.size());
  HOLOCAP_RETURN_IF_ERROR(d.jtr.Write(ctx, g));
  HOLOCAP_RETURN_IF_ERROR(EnqueueSolve(d, iterations));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<float> x, d.x.Download(ctx));
  return Eigen::Map<const Eigen::VectorXf>(x.data(), x.size()).cast<double>().eval();
}

}  // namespace holocap::solver
