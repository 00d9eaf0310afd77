// The non-rigid LM solve on the device (solver/non_rigid_device.cc; maths in
// solver/non_rigid_problem.h). One LM iteration is a fixed sequence of launches with no host wait:
//   evaluate(x)    nr_warp → per view: fill z-buffer, nr_splat, nr_data_view (or, with fixed data
//                  pairs, one nr_data_fixed) → nr_hull (when λ_h > 0) → nr_corr → nr_edges
//                  → nr_reduce_cost                      (per-vertex M_v, h_v; per-edge f, κ, d; costs)
// Once per frame set, before the solves that use E_hull: hull_indicator → hull_box_rows /
// hull_box_cols (3 rounds) → hull_pack, per view (the soft free-space images of §2.2).
//   assemble       nr_assemble (one work-group per 6×6 block, bucketed, local-memory reduction)
//   damp + solve   nr_damping (D = mean diagonal) → nr_precond (6×6 Cholesky inverse of H_kk + μD)
//                  → PCG: pcg_init, pcg_precond, pcg_dot, pcg_spmv, pcg_update_x, pcg_update_p
//                    (or pcg_fused, the same loop in one work-group, for small graphs)
//   step           nr_predict (model decrease) → nr_candidate (R ← exp(ω)R, t += δt)
//   evaluate(x′)   into the candidate buffers
//   decide         nr_lm_decide (one work-item: ρ, Nielsen μ update, stop tests, per-iteration
//                  record) → nr_commit (copy candidate → current when accepted)
// Every kernel of an iteration returns at once when lm[LM_STOPPED] is set (uniform early exit), so
// iterations enqueued past convergence cost a launch each and change nothing.
//
// Atomics-free assembly: JᵀJ block (a, b) = Σ over its bucket of (vertex v, slot s, slot s′)
// w_s w_s′ B_sᵀ M_v B_s′ with B_s = [−[a_s]×, I] and M_v the vertex's 3×3 metric summed over its
// data residuals and correspondences (pre-global frame), plus its (directed edge, role) ARAP terms.
// The per-vertex sums are written by one work-item per vertex (views are separate launches that
// add in order), so no float atomics are needed anywhere; the z-buffer uses atomic_min on int µm.
#pragma OPENCL FP_CONTRACT OFF
#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double real;
#else
typedef float real;
#endif

#define NR_REDUCE 256  // work-group size of the single-group reductions

// LM state (real array).
#define LM_COST 0
#define LM_MU 1
#define LM_NU 2
#define LM_REJECTIONS 3
#define LM_STOPPED 4
#define LM_TERMINATION 5  // 0 running, 1 converged, 2 no progress, 3 non-finite, 4 no residuals
#define LM_ITERATIONS 6
#define LM_ACCEPTED 7
#define LM_PRED 8
#define LM_SIZE 16
// Per-iteration record (real): data, corr, reg, total, data residuals, μ, predicted, accepted, hull,
// colour.
#define ST_STRIDE 10
// Per-vertex metric (float × 14): M xx xy xz yy yz zz, h x y z, data cost, corr cost, data count,
// hull cost, colour cost.
#define VM_STRIDE 14
// Costs per evaluation slot (real): data, corr, reg, data count, hull, colour.
#define CO_STRIDE 6
// Per directed edge (float × 8): f xyz, κ = λ_r w_ij ρ′, d xyz, cost.
#define ED_STRIDE 8

typedef struct {
  float data_weight;
  float corr_tau;
  float reg_tau;
  float min_depth_m;
  float gate2;        // distance gate², m²
  float normal_gate;
  float rel_tol;
  float initial_mu;
  int slack_um;
  int splat_r;
  int num_vertices;
  int num_edges;
  int num_nodes;
  int num_corr;       // correspondences with confidence > 0
  int max_rejections;
  int hull_views;     // views in the hull fields (0: no E_hull)
  float hull_weight;  // λ_h
  float hull_step;    // central-difference step of ∇H, m
  float hull_margin;  // depth carving starts this far in front of the observed depth, m
  float hull_inv_ramp;  // 1 / the carving ramp length, 1/m
  float color_weight;   // λ_col; 0: no E_color (also when the key has no luminances)
  float color_tau;      // τ_col
  int pad1, pad2;
} NrParams;

static inline int nr_stopped(__global const real* lm) { return lm[LM_STOPPED] != (real)0; }

// ((m0·x + m1·y) + m2·z) + t with row-major 3×4 m: the host's order (no fused multiply-add).
static inline float3 apply34(__global const float* m, float3 p) {
  float3 o;
  o.x = ((m[0] * p.x + m[1] * p.y) + m[2] * p.z) + m[3];
  o.y = ((m[4] * p.x + m[5] * p.y) + m[6] * p.z) + m[7];
  o.z = ((m[8] * p.x + m[9] * p.y) + m[10] * p.z) + m[11];
  return o;
}
static inline float3 rotate34(__global const float* m, float3 p) {
  return (float3)((m[0] * p.x + m[1] * p.y) + m[2] * p.z, (m[4] * p.x + m[5] * p.y) + m[6] * p.z,
                  (m[8] * p.x + m[9] * p.y) + m[10] * p.z);
}
// Rᵀp for the rotation part of a row-major 3×4.
static inline float3 rotate34_t(__global const float* m, float3 p) {
  return (float3)(m[0] * p.x + m[4] * p.y + m[8] * p.z, m[1] * p.x + m[5] * p.y + m[9] * p.z,
                  m[2] * p.x + m[6] * p.y + m[10] * p.z);
}
static inline float3 rot9(__global const float* R, float3 p) {
  return (float3)((R[0] * p.x + R[1] * p.y) + R[2] * p.z, (R[3] * p.x + R[4] * p.y) + R[5] * p.z,
                  (R[6] * p.x + R[7] * p.y) + R[8] * p.z);
}
static inline float dot3(float3 a, float3 b) { return (a.x * b.x + a.y * b.y) + a.z * b.z; }
static inline float3 cross3(float3 a, float3 b) {
  return (float3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline int depth_um(float z) { return (int)(z * 1.0e6f); }

static inline float robust_rho(float s, float tau) {
  const float t2 = tau * tau;
  return s < t2 ? s * (1.0f - s / (2.0f * t2)) : 0.5f * t2;
}
static inline float robust_drho(float s, float tau) {
  const float t2 = tau * tau;
  return s < t2 ? 1.0f - s / t2 : 0.0f;
}

// A scalar residual r with ∂r/∂ṽ = mᵀ G_Rᵀ (m in the pre-global frame) into a vertex metric:
// M += w m mᵀ, h += w r m (the data term passes −r: its ∂r/∂ṽ is −n_dᵀ).
static inline void add_scalar_residual(__global float* o, const float w, const float r, const float3 m) {
  o[0] += w * m.x * m.x;
  o[1] += w * m.x * m.y;
  o[2] += w * m.x * m.z;
  o[3] += w * m.y * m.y;
  o[4] += w * m.y * m.z;
  o[5] += w * m.z * m.z;
  o[6] += w * r * m.x;
  o[7] += w * r * m.y;
  o[8] += w * r * m.z;
}

// ---------------------------------------------------------------------------------------------
// Evaluation

// One work-item per key vertex: the warp (fusion::WarpPoint/WarpNormal, in the host's order), the
// arms a_s = R_k(v − g_k) and a cleared metric.
__kernel void nr_warp(__global const float4* key_vertex, __global const float4* key_normal,
                      __global const int* skin_nodes, __global const float* skin_weights,
                      __global const float4* node_pos, __global const float* rotations,
                      __global const float4* translations, __global const float* global_rt,
                      __global float4* warped, __global float4* warped_n, __global float4* arms,
                      __global float* vmet, __global const real* lm, const NrParams p) {
  const int v = get_global_id(0);
  if (v >= p.num_vertices || nr_stopped(lm)) return;
  const float3 x = key_vertex[v].xyz, n = key_normal[v].xyz;
  float3 b = (float3)(0.0f), nb = (float3)(0.0f);
  float total = 0.0f;
  for (int s = 0; s < 4; ++s) {
    const int k = skin_nodes[4 * v + s];
    float3 a = (float3)(0.0f);
    if (k >= 0) {
      const float w = skin_weights[4 * v + s];
      const float3 g = node_pos[k].xyz;
      const float3 t = translations[k].xyz;
      a = rot9(rotations + 9 * k, x - g);
      b.x = b.x + w * ((a.x + g.x) + t.x);
      b.y = b.y + w * ((a.y + g.y) + t.y);
      b.z = b.z + w * ((a.z + g.z) + t.z);
      const float3 rn = rot9(rotations + 9 * k, n);
      nb.x = nb.x + w * rn.x;
      nb.y = nb.y + w * rn.y;
      nb.z = nb.z + w * rn.z;
      total = total + w;
    }
    arms[4 * v + s] = (float4)(a, 0.0f);
  }
  if (!(total > 0.0f)) {
    b = x;
    nb = n;
  }
  warped[v] = (float4)(apply34(global_rt, b), 1.0f);
  const float3 gn = rotate34(global_rt, nb);
  const float len = sqrt(dot3(gn, gn));
  warped_n[v] = len > 0.0f ? (float4)(gn / len, 0.0f) : (float4)(0.0f);
  for (int i = 0; i < VM_STRIDE; ++i) vmet[VM_STRIDE * v + i] = 0.0f;
}

// Projection shared by the splat and the association (the host's AssociateData order).
static inline int nr_project(__constant const CameraParams* cam, __global const float* depth_T_world, float3 pw,
                             float min_depth, float3* pc, int* px, int* py) {
  *pc = apply34(depth_T_world, pw);
  if (!((*pc).z > min_depth) || !((*pc).z < 2000.0f)) return 0;
  const float u = cam->fx * (*pc).x / (*pc).z + cam->cx;
  const float vv = cam->fy * (*pc).y / (*pc).z + cam->cy;
  if (!(fabs(u) < 1e6f) || !(fabs(vv) < 1e6f)) return 0;
  *px = (int)floor(u + 0.5f);
  *py = (int)floor(vv + 0.5f);
  return 1;
}

// One work-item per warped vertex: atomic_min of its depth (µm) over a (2r+1)² splat.
__kernel void nr_splat(__global const float4* warped, __constant const CameraParams* cam,
                       __global const float* depth_T_world, volatile __global int* zbuf, __global const real* lm,
                       const NrParams p) {
  const int v = get_global_id(0);
  if (v >= p.num_vertices || nr_stopped(lm)) return;
  float3 pc;
  int px, py;
  if (!nr_project(cam, depth_T_world, warped[v].xyz, p.min_depth_m, &pc, &px, &py)) return;
  const int z = depth_um(pc.z);
  for (int dy = -p.splat_r; dy <= p.splat_r; ++dy)
    for (int dx = -p.splat_r; dx <= p.splat_r; ++dx) {
      const int x = px + dx, y = py + dy;
      if (x < 0 || y < 0 || x >= cam->width || y >= cam->height) continue;
      // Test before the atomic: depths only decrease, so a pixel already nearer needs no locked
      // instruction (most of a splat's pixels are; the locked compare-and-swap loop was 73 % of
      // this kernel on PoCL).
      const int pix = y * cam->width + x;
      if (z < zbuf[pix]) atomic_min(&zbuf[pix], z);
    }
}

// One work-item per vertex, one launch per view: the §5.1 gates, then the point-to-plane residual
// r = n_dᵀ(p − ṽ) added to the vertex metric in the pre-global frame (m = G_Rᵀ n_d):
// M += λ m mᵀ, h += −λ r m, cost += λ r². With E_color on, the same pixel's luminance against the
// vertex's: r_c = I − c, ∂r_c/∂ṽ = g = R_dwᵀ (g_u ∂u/∂X + g_v ∂v/∂X), κ = λ_col ρ′(r_c²):
// M += κ m mᵀ, h += κ r_c m (m = G_Rᵀ g), cost += λ_col φ(r_c², τ_col).
__kernel void nr_data_view(__global const float4* warped, __global const float4* warped_n, __global float* vmet,
                           __constant const CameraParams* cam, __global const float* depth_T_world,
                           __global const float* world_T_depth, __global const int* zbuf,
                           __global const float4* view_vertex, __global const float4* view_normal,
                           __global const float* global_rt, __global const float* key_intensity,
                           __global const float* view_intensity, __global const float* view_gradient,
                           __global const real* lm, const NrParams p) {
  const int v = get_global_id(0);
  if (v >= p.num_vertices || nr_stopped(lm) || !(p.data_weight > 0.0f)) return;
  const float3 vt = warped[v].xyz;
  float3 pc;
  int px, py;
  if (!nr_project(cam, depth_T_world, vt, p.min_depth_m, &pc, &px, &py)) return;
  if (px < 0 || py < 0 || px >= cam->width || py >= cam->height) return;
  const int pix = py * cam->width + px;
  if (depth_um(pc.z) > zbuf[pix] + p.slack_um) return;
  const float4 dv = view_vertex[pix], dn = view_normal[pix];
  if (!(dv.w > 0.0f) || !(dn.w > 0.0f)) return;
  if (!isfinite(dv.x) || !isfinite(dv.y) || !isfinite(dv.z) || !isfinite(dn.x) || !isfinite(dn.y) || !isfinite(dn.z))
    return;
  const float3 pw = apply34(world_T_depth, dv.xyz);
  const float3 nw = rotate34(world_T_depth, dn.xyz);
  const float3 diff = pw - vt;
  if (!(dot3(diff, diff) < p.gate2)) return;
  if (!(dot3(warped_n[v].xyz, nw) > p.normal_gate)) return;
  const float r = dot3(nw, diff);
  const float3 m = rotate34_t(global_rt, nw);
  const float lam = p.data_weight;
  __global float* o = vmet + VM_STRIDE * v;
  add_scalar_residual(o, lam, -r, m);
  o[9] += lam * r * r;
  o[11] += 1.0f;
  if (!(p.color_weight > 0.0f)) return;
  const float I = view_intensity[pix], c = key_intensity[v];
  if (!(I > 0.0f) || !(c > 0.0f)) return;
  const float rc = I - c;
  const float iz = 1.0f / pc.z;
  const float gu = view_gradient[2 * pix], gv = view_gradient[2 * pix + 1];
  // g_u ∂u/∂X + g_v ∂v/∂X in the depth frame, then to world by R_dwᵀ (depth_T_world's rotation).
  const float3 gd = (float3)(gu * cam->fx * iz, gv * cam->fy * iz,
                             -(gu * cam->fx * pc.x + gv * cam->fy * pc.y) * iz * iz);
  const float3 gw = rotate34_t(depth_T_world, gd);
  const float3 mc = rotate34_t(global_rt, gw);
  const float s = rc * rc;
  const float kappa = p.color_weight * robust_drho(s, p.color_tau);
  add_scalar_residual(o, kappa, rc, mc);
  o[13] += p.color_weight * robust_rho(s, p.color_tau);
}

// One work-item per vertex, the fixed-association form of nr_data_view: the vertex's (point,
// normal) pairs (world frame, CSR by vertex in view order, host-built once per solve) instead of
// the projective search, with nr_data_view's arithmetic so a pair contributes bit-identically.
__kernel void nr_data_fixed(__global const float4* warped, __global float* vmet, __global const int* data_offsets,
                            __global const float4* data_points, __global const float4* data_normals,
                            __global const float* global_rt, __global const real* lm, const NrParams p) {
  const int v = get_global_id(0);
  if (v >= p.num_vertices || nr_stopped(lm) || !(p.data_weight > 0.0f)) return;
  const int begin = data_offsets[v], end = data_offsets[v + 1];
  if (begin == end) return;
  const float3 vt = warped[v].xyz;
  const float lam = p.data_weight;
  __global float* o = vmet + VM_STRIDE * v;
  for (int c = begin; c < end; ++c) {
    const float3 pw = data_points[c].xyz, nw = data_normals[c].xyz;
    const float3 diff = pw - vt;
    const float r = dot3(nw, diff);
    const float3 m = rotate34_t(global_rt, nw);
    add_scalar_residual(o, lam, -r, m);
    o[9] += lam * r * r;
    o[11] += 1.0f;
  }
}

// ---------------------------------------------------------------------------------------------
// E_hull (§2.2, §5.2): the visual hull in image space. Per view, S(u) ∈ [0, 1] is the fraction of
// background pixels (outside the frame's foreground mask; without a mask, pixels without valid
// depth) under three rounds of a (2r+1)-pixel box
// filter, edge pixels replicated: integer running sums, so the host reference
// (solver/hull_field.cc) gets the same bits. A point X that projects into a view at pixel u is free
// in that view by f = max(clamp((S(u) − 0.7)/0.3, 0, 1), carve): the silhouette term is 0 inside
// the silhouette and on its edge (S ≈ 0.5 there; the level 0.7 keeps the soft union below from
// adding up the edge values of the views that see a point at grazing angle: on the test cylinder
// p95 of H on the surface 0.42 at level 0.5, 0 at 0.7) and rises to 1 over the filter's
// half-width outside it; carve = clamp((d − margin −
// z)/ramp, 0, 1) with d the nearest depth around the pixel, i.e. X lies in front of the observed surface
// (F4D's "in front of valid depth" rule). H(X) = 1 − Π_views (1 − f), the soft union of free space,
// 0 inside the visual hull; views X does not project into (or lies behind) give no vote.

#define HULL_LEVEL 0.7f  // kHullLevel in solver/non_rigid_problem.cc

#define HULL_CARVE_RADIUS 2  // the depth carving reads the nearest depth within ±2 pixels

// One work-item per pixel of the data level (width × height): 1 for background, else 0. With a
// silhouette (level 0, width0 wide, `scale` = 2^level level-0 pixels per data pixel) a pixel is
// background when no level-0 pixel of its block is the subject; without one (the frame had no
// mask), when its vertex is invalid. Also the carving depth: z where the vertex is valid, else +∞.
__kernel void hull_indicator(__global const float4* vertex, __global const uchar* silhouette, const int has_silhouette,
                             const int width, const int height, const int width0, const int scale,
                             __global int* out, __global float* depth) {
  const int i = get_global_id(0);
  if (i >= width * height) return;
  const float4 v = vertex[i];
  int background = v.w > 0.0f ? 0 : 1;
  if (has_silhouette) {
    const int x = i % width, y = i / width;
    background = 1;
    for (int dy = 0; dy < scale; ++dy)
      for (int dx = 0; dx < scale; ++dx)
        if (silhouette[(y * scale + dy) * width0 + x * scale + dx] != 0) background = 0;
  }
  out[i] = background;
  depth[i] = v.w > 0.0f ? v.z : INFINITY;
}

// Minimum over ±HULL_CARVE_RADIUS along rows (columns = 0) or along columns (columns = 1), edges
// clipped, one work-item per pixel. Exact, so the host gets the same values.
__kernel void hull_min_line(__global const float* in, __global float* out, const int width, const int height,
                            const int columns) {
  const int i = get_global_id(0);
  if (i >= width * height) return;
  const int x = i % width, y = i / width;
  const int at = columns ? y : x, length = columns ? height : width, step = columns ? width : 1;
  float m = INFINITY;
  for (int k = max(at - HULL_CARVE_RADIUS, 0); k <= min(at + HULL_CARVE_RADIUS, length - 1); ++k)
    m = fmin(m, in[i + (k - at) * step]);
  out[i] = m;
}

// Box sums of radius r along rows, one work-item per row, edges replicated (exact in int).
__kernel void hull_box_rows(__global const int* in, __global int* out, const int width, const int height,
                            const int r) {
  const int y = get_global_id(0);
  if (y >= height) return;
  __global const int* row = in + y * width;
  __global int* o = out + y * width;
  int s = 0;
  for (int k = -r; k <= r; ++k) s += row[clamp(k, 0, width - 1)];
  for (int x = 0; x < width; ++x) {
    o[x] = s;
    s += row[min(x + r + 1, width - 1)] - row[max(x - r, 0)];
  }
}

// The same along columns, one work-item per column.
__kernel void hull_box_cols(__global const int* in, __global int* out, const int width, const int height,
                            const int r) {
  const int x = get_global_id(0);
  if (x >= width) return;
  int s = 0;
  for (int k = -r; k <= r; ++k) s += in[clamp(k, 0, height - 1) * width + x];
  for (int y = 0; y < height; ++y) {
    out[y * width + x] = s;
    s += in[min(y + r + 1, height - 1) * width + x] - in[max(y - r, 0) * width + x];
  }
}

// texels[offset + i] = (S, depth): S = sum / (2r+1)⁶ (exact in float for r ≤ 7), depth the
// nearest valid depth within ±HULL_CARVE_RADIUS pixels (0 when none): a point counts as in front of
// the surface only when it is in front of every depth near its pixel, so the rounding to a pixel
// beside a depth edge (an arm's contour over the torso) does not carve the arm.
__kernel void hull_pack(__global const int* sums, __global const float* near_depth, __global float2* texels,
                        const int offset, const int n, const float norm) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const float d = near_depth[i];
  texels[offset + i] = (float2)((float)sums[i] / norm, isfinite(d) ? d : 0.0f);
}

// f of one view (the comment above); info = (texel offset, width, height, unused), T the view's
// depth_T_world rows. The host mirrors this operation for operation (HullValue).
static inline float hull_view_free(__global const float2* texels, const int4 info, __global const CameraParams* cam,
                                   __global const float* T, const float3 X, const NrParams p) {
  const float3 pc = apply34(T, X);
  if (!(pc.z > p.min_depth_m)) return 0.0f;
  const float u = cam->fx * pc.x / pc.z + cam->cx;
  const float v = cam->fy * pc.y / pc.z + cam->cy;
  const int w = info.y, h = info.z;
  if (!(u >= 0.0f) || !(v >= 0.0f) || !(u <= (float)(w - 1)) || !(v <= (float)(h - 1))) return 0.0f;
  const int x0 = (int)u, y0 = (int)v;
  const int x1 = min(x0 + 1, w - 1), y1 = min(y0 + 1, h - 1);
  const float ax = u - (float)x0, ay = v - (float)y0;
  __global const float2* t = texels + info.x;
  const float s00 = t[y0 * w + x0].x, s10 = t[y0 * w + x1].x, s01 = t[y1 * w + x0].x, s11 = t[y1 * w + x1].x;
  const float s0 = s00 + ax * (s10 - s00);
  const float s1 = s01 + ax * (s11 - s01);
  const float s = s0 + ay * (s1 - s0);
  float f = clamp((s - HULL_LEVEL) * (1.0f / (1.0f - HULL_LEVEL)), 0.0f, 1.0f);
  const int xn = min((int)(u + 0.5f), w - 1), yn = min((int)(v + 0.5f), h - 1);
  const float d = t[yn * w + xn].y;
  if (d > 0.0f) f = fmax(f, clamp(((d - p.hull_margin) - pc.z) * p.hull_inv_ramp, 0.0f, 1.0f));
  return f;
}

static inline float hull_value(__global const float2* texels, __global const int4* info,
                               __global const CameraParams* cams, __global const float* T, const float3 X,
                               const NrParams p) {
  float keep = 1.0f;
  for (int n = 0; n < p.hull_views; ++n) keep = keep * (1.0f - hull_view_free(texels, info[n], cams + n, T + 12 * n, X, p));
  return 1.0f - keep;
}

// One work-item per vertex, after the data term: a vertex with no data residual in any view gets
// r = H(ṽ) with ∂r/∂ṽ = ∇H by central differences (step hull_step): M += λ_h m mᵀ, h += λ_h r m,
// cost += λ_h r², m = G_Rᵀ ∇H.
__kernel void nr_hull(__global const float4* warped, __global float* vmet, __global const float2* texels,
                      __global const int4* info, __global const CameraParams* cams, __global const float* T,
                      __global const float* global_rt, __global const real* lm, const NrParams p) {
  const int v = get_global_id(0);
  if (v >= p.num_vertices || nr_stopped(lm) || !(p.hull_weight > 0.0f) || p.hull_views <= 0) return;
  __global float* o = vmet + VM_STRIDE * v;
  if (o[11] > 0.0f) return;
  const float3 X = warped[v].xyz;
  const float r = hull_value(texels, info, cams, T, X, p);
  const float e = p.hull_step;
  const float inv = 1.0f / (2.0f * e);
  float3 g;
  g.x = (hull_value(texels, info, cams, T, X + (float3)(e, 0.0f, 0.0f), p) -
         hull_value(texels, info, cams, T, X - (float3)(e, 0.0f, 0.0f), p)) * inv;
  g.y = (hull_value(texels, info, cams, T, X + (float3)(0.0f, e, 0.0f), p) -
         hull_value(texels, info, cams, T, X - (float3)(0.0f, e, 0.0f), p)) * inv;
  g.z = (hull_value(texels, info, cams, T, X + (float3)(0.0f, 0.0f, e), p) -
         hull_value(texels, info, cams, T, X - (float3)(0.0f, 0.0f, e), p)) * inv;
  if (r == 0.0f && g.x == 0.0f && g.y == 0.0f && g.z == 0.0f) return;
  const float3 m = rotate34_t(global_rt, g);
  const float lam = p.hull_weight;
  add_scalar_residual(o, lam, r, m);
  o[12] += lam * r * r;
}

// One work-item per vertex: its correspondences (CSR, host-sorted by vertex; target.w = λ_c·c).
// f = ṽ − q, K = ρ′I: M += κI, h += κ G_Rᵀ f, cost += λ_c c φ(‖f‖²).
__kernel void nr_corr(__global const float4* warped, __global float* vmet, __global const int* corr_offsets,
                      __global const float4* corr_targets, __global const float* global_rt,
                      __global const real* lm, const NrParams p) {
  const int v = get_global_id(0);
  if (v >= p.num_vertices || nr_stopped(lm)) return;
  const int begin = corr_offsets[v], end = corr_offsets[v + 1];
  if (begin == end) return;
  const float3 vt = warped[v].xyz;
  __global float* o = vmet + VM_STRIDE * v;
  for (int c = begin; c < end; ++c) {
    const float4 q = corr_targets[c];
    const float3 f = vt - q.xyz;
    const float s = dot3(f, f);
    const float kappa = q.w * robust_drho(s, p.corr_tau);
    const float3 fl = rotate34_t(global_rt, f);
    o[0] += kappa;
    o[3] += kappa;
    o[5] += kappa;
    o[6] += kappa * fl.x;
    o[7] += kappa * fl.y;
    o[8] += kappa * fl.z;
    o[10] += q.w * robust_rho(s, p.corr_tau);
  }
}

// One work-item per directed edge i → j: f = R_i(g_j − g_i) + g_i + t_i − (g_j + t_j), d, κ, cost.
__kernel void nr_edges(__global const float4* node_pos, __global const float* rotations,
                       __global const float4* translations, __global const int* edge_source,
                       __global const int* edge_target, __global const float* edge_weight, __global float* edge_out,
                       __global const real* lm, const NrParams p) {
  const int e = get_global_id(0);
  if (e >= p.num_edges || nr_stopped(lm)) return;
  const int i = edge_source[e], j = edge_target[e];
  const float3 gi = node_pos[i].xyz, gj = node_pos[j].xyz;
  const float3 d = rot9(rotations + 9 * i, gj - gi);
  const float3 f = d + gi + translations[i].xyz - gj - translations[j].xyz;
  const float s = dot3(f, f);
  const float w = edge_weight[e];  // λ_r · w_ij
  __global float* o = edge_out + ED_STRIDE * e;
  o[0] = f.x;
  o[1] = f.y;
  o[2] = f.z;
  o[3] = w * robust_drho(s, p.reg_tau);
  o[4] = d.x;
  o[5] = d.y;
  o[6] = d.z;
  o[7] = w * robust_rho(s, p.reg_tau);
}

// One work-group of NR_REDUCE: costs[CO_STRIDE·slot + (data, corr, reg, data count, hull, colour)].
__kernel void nr_reduce_cost(__global const float* vmet, __global const float* edge_out, __global real* costs,
                             const int slot, __global const real* lm, const NrParams p) {
  if (nr_stopped(lm)) return;
  __local real scratch[CO_STRIDE * NR_REDUCE];
  const int lid = get_local_id(0);
  real acc[CO_STRIDE] = {0, 0, 0, 0, 0, 0};
  for (int v = lid; v < p.num_vertices; v += NR_REDUCE) {
    acc[0] += vmet[VM_STRIDE * v + 9];
    acc[1] += vmet[VM_STRIDE * v + 10];
    acc[3] += vmet[VM_STRIDE * v + 11];
    acc[4] += vmet[VM_STRIDE * v + 12];
    acc[5] += vmet[VM_STRIDE * v + 13];
  }
  for (int e = lid; e < p.num_edges; e += NR_REDUCE) acc[2] += edge_out[ED_STRIDE * e + 7];
  for (int k = 0; k < CO_STRIDE; ++k) scratch[CO_STRIDE * lid + k] = acc[k];
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int stride = NR_REDUCE / 2; stride > 0; stride >>= 1) {
    if (lid < stride)
      for (int k = 0; k < CO_STRIDE; ++k) scratch[CO_STRIDE * lid + k] += scratch[CO_STRIDE * (lid + stride) + k];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  if (lid < CO_STRIDE) costs[CO_STRIDE * slot + lid] = scratch[lid];
}

// ---------------------------------------------------------------------------------------------
// Assembly

// X (row-major 3×3) = [a]× M for symmetric M given as (xx, xy, xz, yy, yz, zz).
static inline void hat_times(float3 a, const float* M, float* X) {
  const float m[9] = {M[0], M[1], M[2], M[1], M[3], M[4], M[2], M[4], M[5]};
  // [a]× rows: (0, −az, ay), (az, 0, −ax), (−ay, ax, 0)
  for (int j = 0; j < 3; ++j) {
    X[0 * 3 + j] = -a.z * m[3 + j] + a.y * m[6 + j];
    X[1 * 3 + j] = a.z * m[0 + j] - a.x * m[6 + j];
    X[2 * 3 + j] = -a.y * m[0 + j] + a.x * m[3 + j];
  }
}
// Y = X [b]× for row-major X.
static inline void times_hat(const float* X, float3 b, float* Y) {
  // [b]× columns: c0 = (0, bz, −by), c1 = (−bz, 0, bx), c2 = (by, −bx, 0)
  for (int i = 0; i < 3; ++i) {
    const float x0 = X[3 * i], x1 = X[3 * i + 1], x2 = X[3 * i + 2];
    Y[3 * i + 0] = x1 * b.z - x2 * b.y;
    Y[3 * i + 1] = -x0 * b.z + x2 * b.x;
    Y[3 * i + 2] = x0 * b.y - x1 * b.x;
  }
}

// acc (6×6 row-major) += c · [TL TR; BL BR] with 3×3 row-major parts (null = zero).
static inline void add_block(float* acc, float c, const float* TL, const float* TR, const float* BL, const float* BR) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      if (TL) acc[6 * i + j] += c * TL[3 * i + j];
      if (TR) acc[6 * i + 3 + j] += c * TR[3 * i + j];
      if (BL) acc[6 * (3 + i) + j] += c * BL[3 * i + j];
      if (BR) acc[6 * (3 + i) + 3 + j] += c * BR[3 * i + j];
    }
}

// One work-group per block (a, b), of the size the host chooses (a power of two); scratch: 42 floats
// per work-item. Blocks < num_nodes are node a's diagonal and also produce Jᵀr.
__kernel void nr_assemble(__global const int* block_row, __global const int* block_col,
                          __global const int* vertex_offsets, __global const int* vertex_entries,
                          __global const int* edge_offsets, __global const int* edge_entries,
                          __global const float* skin_weights, __global const float4* arms, __global const float* vmet,
                          __global const float* edge_out, __global float* jtj, __global float* jtr,
                          __global const real* lm, const NrParams p, __local float* scratch) {
  if (nr_stopped(lm)) return;
  const int blk = get_group_id(0);
  const int lid = get_local_id(0);
  const int wg = get_local_size(0);
  const int diagonal = blk < p.num_nodes;
  float acc[42];
  for (int k = 0; k < 42; ++k) acc[k] = 0.0f;
  float X[9], Y[9], Z[9];
  for (int e = vertex_offsets[blk] + lid; e < vertex_offsets[blk + 1]; e += wg) {
    const int packed = vertex_entries[e];
    const int v = packed >> 4, sa = (packed >> 2) & 3, sb = packed & 3;
    const float wab = skin_weights[4 * v + sa] * skin_weights[4 * v + sb];
    const float3 aa = arms[4 * v + sa].xyz, ab = arms[4 * v + sb].xyz;
    __global const float* mv = vmet + VM_STRIDE * v;
    const float M[6] = {mv[0], mv[1], mv[2], mv[3], mv[4], mv[5]};
    const float Mf[9] = {M[0], M[1], M[2], M[1], M[3], M[4], M[2], M[4], M[5]};
    hat_times(aa, M, X);  // [a_a]× M
    times_hat(X, ab, Y);  // [a_a]× M [a_b]×
    // Z = M [a_b]× = −([a_b]× M)ᵀ … computed directly.
    times_hat(Mf, ab, Z);
    for (int k = 0; k < 9; ++k) {
      Y[k] = -Y[k];
      Z[k] = -Z[k];
    }
    add_block(acc, wab, Y, X, Z, Mf);
    if (diagonal && sa == sb) {
      const float w = skin_weights[4 * v + sa];
      const float3 h = (float3)(mv[6], mv[7], mv[8]);
      const float3 ah = cross3(aa, h);
      acc[36] += w * ah.x;
      acc[37] += w * ah.y;
      acc[38] += w * ah.z;
      acc[39] += w * h.x;
      acc[40] += w * h.y;
      acc[41] += w * h.z;
    }
  }
  const float I3[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const float mI3[9] = {-1, 0, 0, 0, -1, 0, 0, 0, -1};
  for (int e = edge_offsets[blk] + lid; e < edge_offsets[blk + 1]; e += wg) {
    const int packed = edge_entries[e];
    const int edge = packed >> 2, role = packed & 3;
    __global const float* eo = edge_out + ED_STRIDE * edge;
    const float3 f = (float3)(eo[0], eo[1], eo[2]);
    const float kappa = eo[3];
    const float3 d = (float3)(eo[4], eo[5], eo[6]);
    // D = [d]× (row-major), D² via times_hat.
    const float D[9] = {0, -d.z, d.y, d.z, 0, -d.x, -d.y, d.x, 0};
    float mD[9], mD2[9];
    for (int k = 0; k < 9; ++k) mD[k] = -D[k];
    times_hat(D, d, X);  // D²
    for (int k = 0; k < 9; ++k) mD2[k] = -X[k];
    if (role == 0) {  // tail diagonal: κ[−D², D; −D, I]
      add_block(acc, kappa, mD2, D, mD, I3);
      const float3 df = cross3(d, f);
      acc[36] += kappa * df.x;
      acc[37] += kappa * df.y;
      acc[38] += kappa * df.z;
      acc[39] += kappa * f.x;
      acc[40] += kappa * f.y;
      acc[41] += kappa * f.z;
    } else if (role == 1) {  // head diagonal: κ[0, 0; 0, I]
      add_block(acc, kappa, 0, 0, 0, I3);
      acc[39] -= kappa * f.x;
      acc[40] -= kappa * f.y;
      acc[41] -= kappa * f.z;
    } else if (role == 2) {  // row = tail, col = head: κ[0, −D; 0, −I]
      add_block(acc, kappa, 0, mD, 0, mI3);
    } else {  // row = head, col = tail: κ[0, 0; D, −I]
      add_block(acc, kappa, 0, 0, D, mI3);
    }
  }
  for (int k = 0; k < 42; ++k) scratch[42 * lid + k] = acc[k];
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int stride = wg / 2; stride > 0; stride >>= 1) {
    if (lid < stride)
      for (int k = 0; k < 42; ++k) scratch[42 * lid + k] += scratch[42 * (lid + stride) + k];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  for (int k = lid; k < 36; k += wg) jtj[36 * blk + k] = scratch[k];
  if (diagonal)
    for (int k = lid; k < 6; k += wg) jtr[6 * blk + k] = scratch[36 + k];
}

// ---------------------------------------------------------------------------------------------
// Damping, preconditioner, PCG

// One work-group of NR_REDUCE: D_j = mean_k H_kk(j, j), floored at 1e-12 · max (§6).
__kernel void nr_damping(__global const float* jtj, __global float* damping, __global const real* lm,
                         const NrParams p) {
  if (nr_stopped(lm)) return;
  __local real scratch[6 * NR_REDUCE];
  const int lid = get_local_id(0);
  real acc[6] = {0, 0, 0, 0, 0, 0};
  for (int k = lid; k < p.num_nodes; k += NR_REDUCE)
    for (int j = 0; j < 6; ++j) acc[j] += jtj[36 * k + 7 * j];
  for (int j = 0; j < 6; ++j) scratch[6 * lid + j] = acc[j];
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int stride = NR_REDUCE / 2; stride > 0; stride >>= 1) {
    if (lid < stride)
      for (int j = 0; j < 6; ++j) scratch[6 * lid + j] += scratch[6 * (lid + stride) + j];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  if (lid == 0) {
    real mx = 0;
    for (int j = 0; j < 6; ++j) mx = fmax(mx, scratch[j] / p.num_nodes);
    const real fl = fmax((real)1e-12 * mx, (real)1e-20);
    for (int j = 0; j < 6; ++j) damping[j] = (float)fmax(scratch[j] / p.num_nodes, fl);
  }
}

// One work-item per node: P_k = (H_kk + μD)⁻¹ by Cholesky (real), stored 36 floats. A block that
// is not positive definite (float round-off on an empty node) falls back to the inverse diagonal.
__kernel void nr_precond(__global const float* jtj, __global const float* damping, __global float* precond,
                         __global const real* lm, const NrParams p) {
  const int k = get_global_id(0);
  if (k >= p.num_nodes || nr_stopped(lm)) return;
  const real mu = lm[LM_MU];
  real A[36], L[36];
  for (int i = 0; i < 36; ++i) {
    A[i] = jtj[36 * k + i];
    L[i] = 0;
  }
  for (int j = 0; j < 6; ++j) A[7 * j] += mu * damping[j];
  int ok = 1;
  for (int j = 0; j < 6 && ok; ++j) {
    real s = A[7 * j];
    for (int q = 0; q < j; ++q) s -= L[6 * j + q] * L[6 * j + q];
    if (!(s > 0)) {
      ok = 0;
      break;
    }
    L[7 * j] = sqrt(s);
    for (int i = j + 1; i < 6; ++i) {
      real t = A[6 * i + j];
      for (int q = 0; q < j; ++q) t -= L[6 * i + q] * L[6 * j + q];
      L[6 * i + j] = t / L[7 * j];
    }
  }
  __global float* out = precond + 36 * k;
  if (!ok) {
    for (int i = 0; i < 36; ++i) out[i] = 0.0f;
    for (int j = 0; j < 6; ++j) out[7 * j] = A[7 * j] > 0 ? (float)(1 / A[7 * j]) : 0.0f;
    return;
  }
  // Columns of A⁻¹: solve L Lᵀ x = e_c.
  for (int c = 0; c < 6; ++c) {
    real y[6], x[6];
    for (int i = 0; i < 6; ++i) {
      real s = (i == c) ? 1 : 0;
      for (int q = 0; q < i; ++q) s -= L[6 * i + q] * y[q];
      y[i] = s / L[7 * i];
    }
    for (int i = 5; i >= 0; --i) {
      real s = y[i];
      for (int q = i + 1; q < 6; ++q) s -= L[6 * q + i] * x[q];
      x[i] = s / L[7 * i];
    }
    for (int i = 0; i < 6; ++i) out[6 * i + c] = (float)x[i];
  }
}

// x = 0, r = b = −g.
__kernel void pcg_init(__global const float* jtr, __global float* x, __global float* r, __global const real* lm,
                       const int n) {
  const int i = get_global_id(0);
  if (i >= n || nr_stopped(lm)) return;
  x[i] = 0.0f;
  r[i] = -jtr[i];
}

// z_k = P_k r_k for node k (pcg_precond, pcg_fused).
static void pcg_precond_node(__global const float* precond, __global const float* r, __global float* z, const int k) {
  __global const float* P = precond + 36 * k;
  for (int i = 0; i < 6; ++i) {
    float s = 0.0f;
    for (int j = 0; j < 6; ++j) s += P[6 * i + j] * r[6 * k + j];
    z[6 * k + i] = s;
  }
}

// q_k = ((H + μD) p)_k for node row k of the full symmetric block matrix (pcg_spmv, pcg_fused).
static void pcg_spmv_node(__global const float* jtj, __global const int* row_offsets,
                          __global const int2* row_entries, __global const float* damping, __global const float* pv,
                          __global float* q, const float mu, const int k) {
  float y[6] = {0, 0, 0, 0, 0, 0};
  for (int e = row_offsets[k]; e < row_offsets[k + 1]; ++e) {
    const int2 en = row_entries[e];
    const int blk = en.x >> 1, transposed = en.x & 1, col = en.y;
    __global const float* B = jtj + 36 * blk;
    __global const float* xc = pv + 6 * col;
    if (!transposed) {
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j) y[i] += B[6 * i + j] * xc[j];
    } else {
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j) y[i] += B[6 * j + i] * xc[j];
    }
  }
  for (int i = 0; i < 6; ++i) q[6 * k + i] = y[i] + mu * damping[i] * pv[6 * k + i];
}

// z_k = P_k r_k, one work-item per node.
__kernel void pcg_precond(__global const float* precond, __global const float* r, __global float* z,
                          __global const real* lm, const int num_nodes) {
  const int k = get_global_id(0);
  if (k >= num_nodes || nr_stopped(lm)) return;
  pcg_precond_node(precond, r, z, k);
}

// One work-group of NR_REDUCE: out[slot] = a·b, also returned to every work-item (pcg_dot,
// pcg_fused: the same order of additions in both). Ends with a barrier (scratch is reused).
static real pcg_group_dot(__global const float* a, __global const float* b, __global real* out, const int slot,
                          const int n, __local real* scratch) {
  const int lid = get_local_id(0);
  real acc = 0;
  for (int i = lid; i < n; i += NR_REDUCE) acc += (real)a[i] * (real)b[i];
  scratch[lid] = acc;
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int stride = NR_REDUCE / 2; stride > 0; stride >>= 1) {
    if (lid < stride) scratch[lid] += scratch[lid + stride];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  const real v = scratch[0];
  if (lid == 0) out[slot] = v;
  barrier(CLK_LOCAL_MEM_FENCE | CLK_GLOBAL_MEM_FENCE);
  return v;
}

__kernel void pcg_dot(__global const float* a, __global const float* b, __global real* out, const int slot,
                      __global const real* lm, const int n) {
  if (nr_stopped(lm)) return;
  __local real scratch[NR_REDUCE];
  pcg_group_dot(a, b, out, slot, n, scratch);
}

// q = (H + μD) p, one work-item per node row of the full symmetric block matrix.
__kernel void pcg_spmv(__global const float* jtj, __global const int* row_offsets, __global const int2* row_entries,
                       __global const float* damping, __global const float* pv, __global float* q,
                       __global const real* lm, const int num_nodes) {
  const int k = get_global_id(0);
  if (k >= num_nodes || nr_stopped(lm)) return;
  pcg_spmv_node(jtj, row_offsets, row_entries, damping, pv, q, (float)lm[LM_MU], k);
}

// α = rz_k / pq_k (0 when either is not positive and finite); x += αp, r −= αq.
// scal[2k] = r_k·z_k, scal[2k+1] = p_k·q_k.
__kernel void pcg_update_x(__global float* x, __global float* r, __global const float* pv, __global const float* q,
                           __global const real* scal, const int k, __global const real* lm, const int n) {
  const int i = get_global_id(0);
  if (i >= n || nr_stopped(lm)) return;
  const real rz = scal[2 * k], pq = scal[2 * k + 1];
  const float alpha = (rz > 0 && pq > 0 && isfinite((float)(rz / pq))) ? (float)(rz / pq) : 0.0f;
  x[i] += alpha * pv[i];
  r[i] -= alpha * q[i];
}

// β = rz_{k+1} / rz_k (0 for k < 0, the first direction); p = z + βp.
__kernel void pcg_update_p(__global float* pv, __global const float* z, __global const real* scal, const int k,
                           __global const real* lm, const int n) {
  const int i = get_global_id(0);
  if (i >= n || nr_stopped(lm)) return;
  if (k < 0) {  // the first direction: p is uninitialised memory, never multiply it (0·NaN = NaN)
    pv[i] = z[i];
    return;
  }
  const real a = scal[2 * k + 2], b = scal[2 * k];
  const float beta = (b > 0 && isfinite((float)(a / b))) ? (float)(a / b) : 0.0f;
  pv[i] = z[i] + beta * pv[i];
}

// The whole PCG loop of pcg_init … pcg_update_p in one work-group of NR_REDUCE, for small graphs,
// where each of the loop's 6 launches per iteration costs more than its work. Every element is
// computed by the same expression as in those kernels and the dot products reduce in pcg_dot's
// order, so x, r and scal come out as the multi-kernel loop's; work-items stride over elements and
// node rows, with a global-memory barrier between the steps (one work-group: OpenCL 1.2 orders
// global memory within it).
__kernel void pcg_fused(__global const float* jtj, __global const int* row_offsets, __global const int2* row_entries,
                        __global const float* damping, __global const float* precond, __global const float* jtr,
                        __global float* x, __global float* r, __global float* z, __global float* pv,
                        __global float* q, __global real* scal, __global const real* lm, const int num_nodes,
                        const int iterations) {
  if (nr_stopped(lm)) return;
  __local real scratch[NR_REDUCE];
  const int lid = get_local_id(0);
  const int n = 6 * num_nodes;
  const float mu = (float)lm[LM_MU];
  for (int i = lid; i < n; i += NR_REDUCE) {
    x[i] = 0.0f;
    r[i] = -jtr[i];
  }
  barrier(CLK_GLOBAL_MEM_FENCE);
  for (int it = -1; it < iterations; ++it) {
    if (it >= 0) {
      for (int k = lid; k < num_nodes; k += NR_REDUCE)
        pcg_spmv_node(jtj, row_offsets, row_entries, damping, pv, q, mu, k);
      barrier(CLK_GLOBAL_MEM_FENCE);
      const real pq = pcg_group_dot(pv, q, scal, 2 * it + 1, n, scratch);
      const real rz = scal[2 * it];
      const float alpha = (rz > 0 && pq > 0 && isfinite((float)(rz / pq))) ? (float)(rz / pq) : 0.0f;
      for (int i = lid; i < n; i += NR_REDUCE) {
        x[i] += alpha * pv[i];
        r[i] -= alpha * q[i];
      }
      barrier(CLK_GLOBAL_MEM_FENCE);
      if (it + 1 == iterations) break;  // the last direction update is not needed
    }
    // z = P r per node, then rz and the direction.
    for (int k = lid; k < num_nodes; k += NR_REDUCE) pcg_precond_node(precond, r, z, k);
    barrier(CLK_GLOBAL_MEM_FENCE);
    const real a = pcg_group_dot(r, z, scal, 2 * it + 2, n, scratch);
    if (it < 0) {
      for (int i = lid; i < n; i += NR_REDUCE) pv[i] = z[i];
    } else {
      const real b = scal[2 * it];
      const float beta = (b > 0 && isfinite((float)(a / b))) ? (float)(a / b) : 0.0f;
      for (int i = lid; i < n; i += NR_REDUCE) pv[i] = z[i] + beta * pv[i];
    }
    barrier(CLK_GLOBAL_MEM_FENCE);
  }
}

// One work-group of NR_REDUCE: lm[LM_PRED] = −gᵀx + xᵀr_cg + μ xᵀDx, the decrease the quadratic
// model predicts for the PCG step x with residual r_cg = −g − (H + μD)x (solver/non_rigid_problem.h);
// NaN when x is not finite.
__kernel void nr_predict(__global const float* jtr, __global const float* x, __global const float* r,
                         __global const float* damping, __global real* lm, const int n) {
  if (nr_stopped(lm)) return;
  __local real scratch[NR_REDUCE];
  const int lid = get_local_id(0);
  const real mu = lm[LM_MU];
  real acc = 0;
  for (int i = lid; i < n; i += NR_REDUCE) {
    const real xi = x[i];
    acc += -(real)jtr[i] * xi + xi * (real)r[i] + mu * (real)damping[i % 6] * xi * xi;
  }
  scratch[lid] = acc;
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int stride = NR_REDUCE / 2; stride > 0; stride >>= 1) {
    if (lid < stride) scratch[lid] += scratch[lid + stride];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  if (lid == 0) lm[LM_PRED] = scratch[0];
}

// One work-item per node: R′ = exp([ω]×) R, t′ = t + δt (Rodrigues, series below 1e-8 rad²).
__kernel void nr_candidate(__global const float* rotations, __global const float4* translations,
                           __global const float* x, __global float* cand_rotations, __global float4* cand_translations,
                           __global const real* lm, const int num_nodes) {
  const int k = get_global_id(0);
  if (k >= num_nodes || nr_stopped(lm)) return;
  const float3 w = (float3)(x[6 * k], x[6 * k + 1], x[6 * k + 2]);
  const float th2 = dot3(w, w);
  float a, b;
  if (th2 < 1e-8f) {
    a = 1.0f - th2 / 6.0f;
    b = 0.5f - th2 / 24.0f;
  } else {
    const float th = sqrt(th2);
    a = sin(th) / th;
    b = (1.0f - cos(th)) / th2;
  }
  const float W[9] = {0, -w.z, w.y, w.z, 0, -w.x, -w.y, w.x, 0};
  float E[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      float ww = 0.0f;
      for (int q = 0; q < 3; ++q) ww += W[3 * i + q] * W[3 * q + j];
      E[3 * i + j] = (i == j ? 1.0f : 0.0f) + a * W[3 * i + j] + b * ww;
    }
  __global const float* R = rotations + 9 * k;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      cand_rotations[9 * k + 3 * i + j] = E[3 * i] * R[j] + E[3 * i + 1] * R[3 + j] + E[3 * i + 2] * R[6 + j];
  cand_translations[k] = translations[k] + (float4)(x[6 * k + 3], x[6 * k + 4], x[6 * k + 5], 0.0f);
}

// ---------------------------------------------------------------------------------------------
// LM bookkeeping

// One work-item, after the start evaluation (costs slot 0).
__kernel void nr_lm_init(__global const real* costs, __global real* lm, const NrParams p) {
  for (int i = 0; i < LM_SIZE; ++i) lm[i] = 0;
  const real total = (((costs[0] + costs[1]) + costs[2]) + costs[4]) + costs[5];
  lm[LM_COST] = total;
  lm[LM_MU] = p.initial_mu;
  lm[LM_NU] = 2;
  if (costs[3] == 0 && p.num_corr == 0) {
    lm[LM_STOPPED] = 1;
    lm[LM_TERMINATION] = 4;
  } else if (!isfinite(total)) {
    lm[LM_STOPPED] = 1;
    lm[LM_TERMINATION] = 3;
  } else if (total == 0) {
    lm[LM_STOPPED] = 1;
    lm[LM_TERMINATION] = 1;
  }
}

// One work-item, after the candidate evaluation (costs slot 1): the accept/reject decision, μ
// update (Nielsen on success, ×ν with ν doubling on failure), the stop tests and the record.
__kernel void nr_lm_decide(__global const real* costs, __global real* lm, __global real* stats, const int iteration,
                           const NrParams p) {
  if (nr_stopped(lm)) {
    lm[LM_ACCEPTED] = 0;
    return;
  }
  const real E = lm[LM_COST];
  const real En =
      (((costs[CO_STRIDE] + costs[CO_STRIDE + 1]) + costs[CO_STRIDE + 2]) + costs[CO_STRIDE + 4]) + costs[CO_STRIDE + 5];
  const real pred = lm[LM_PRED];
  const real mu = lm[LM_MU];
  __global real* st = stats + ST_STRIDE * iteration;
  st[0] = costs[CO_STRIDE];
  st[1] = costs[CO_STRIDE + 1];
  st[2] = costs[CO_STRIDE + 2];
  st[3] = En;
  st[4] = costs[CO_STRIDE + 3];
  st[8] = costs[CO_STRIDE + 4];
  st[9] = costs[CO_STRIDE + 5];
  st[5] = mu;
  st[6] = pred;
  lm[LM_ITERATIONS] = iteration + 1;
  if (!isfinite(pred)) {  // a non-finite step
    st[7] = 0;
    lm[LM_ACCEPTED] = 0;
    lm[LM_STOPPED] = 1;
    lm[LM_TERMINATION] = 3;
    return;
  }
  int accepted = 0;
  real rel = 1;
  if (isfinite(En) && pred > 0 && En < E) {
    const real rho = (E - En) / pred;
    const real t = 2 * rho - 1;
    lm[LM_MU] = mu * fmax((real)(1.0 / 3.0), 1 - t * t * t);
    lm[LM_NU] = 2;
    lm[LM_REJECTIONS] = 0;
    rel = (E - En) / E;
    lm[LM_COST] = En;
    accepted = 1;
  }
  if (pred <= p.rel_tol * lm[LM_COST]) rel = 0;
  st[7] = accepted;
  lm[LM_ACCEPTED] = accepted;
  if (!accepted) {
    lm[LM_MU] = mu * lm[LM_NU];
    lm[LM_NU] = lm[LM_NU] * 2;
    lm[LM_REJECTIONS] += 1;
    if (lm[LM_REJECTIONS] >= p.max_rejections) {
      lm[LM_STOPPED] = 1;
      lm[LM_TERMINATION] = 2;
      return;
    }
  }
  if (rel < p.rel_tol || (accepted && En == 0)) {
    lm[LM_STOPPED] = 1;
    lm[LM_TERMINATION] = 1;
  }
}

// Copies the candidate state and its evaluation into the current one when the last decision
// accepted; one work-item per element of the largest array.
__kernel void nr_commit(__global const real* lm, __global const float* cand_rotations,
                        __global const float4* cand_translations, __global const float4* cand_arms,
                        __global const float* cand_vmet, __global const float* cand_edge_out,
                        __global float* rotations, __global float4* translations, __global float4* arms,
                        __global float* vmet, __global float* edge_out, const NrParams p) {
  if (lm[LM_ACCEPTED] == (real)0) return;
  const int i = get_global_id(0);
  if (i < p.num_nodes) {
    for (int j = 0; j < 9; ++j) rotations[9 * i + j] = cand_rotations[9 * i + j];
    translations[i] = cand_translations[i];
  }
  if (i < p.num_vertices) {
    for (int s = 0; s < 4; ++s) arms[4 * i + s] = cand_arms[4 * i + s];
    for (int j = 0; j < VM_STRIDE; ++j) vmet[VM_STRIDE * i + j] = cand_vmet[VM_STRIDE * i + j];
  }
  if (i < p.num_edges)
    for (int j = 0; j < ED_STRIDE; ++j) edge_out[ED_STRIDE * i + j] = cand_edge_out[ED_STRIDE * i + j];
}
