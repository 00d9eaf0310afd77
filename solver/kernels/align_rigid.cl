// Frame-to-model rigid tracking (solver/align_rigid.cc): per iteration
//   rigid_reduce (one work-item per pixel stride, work-group tree reduction in local memory)
//   → rigid_sum_partials (NV work-items, one per value) → rigid_solve (one work-item: damped
//   Cholesky 6×6 solve, SE(3) exp, pose update in the device state).
// The pose never leaves the device between iterations. Built with the registry's default options
// (so WarmUp() covers it): `real` is double when the device defines cl_khr_fp64, else float, and the
// host checks DeviceInfo::fp64 (the same extension) to read it. RIGID_WG is the reduce work-group
// size (a power of two ≥ NV), 128 unless -DRIGID_WG is given.
//
// The unknown is T = reference_T_live (the model maps are in the reference camera frame), updated
// on the left: T ← exp(ξ)·T, ξ = (ω, υ) with ω the rotation part (radians) and υ the translation
// part (metres). Residuals:
//   ICP (live pixel i): p = T·v_i, u = round(π_ref(p)), r = n_m(u)·(p − m(u)),
//       J = [(p × n_m)ᵀ, n_mᵀ]; gates |p − m| < distance_gate, (R·n_i)·n_m > cos(angle gate).
//   Photometric (model pixel j): q = T⁻¹·m_j, r = λ·(I_live(π_live(q)) − I_model(j)), bilinear;
//       J = λ·∇I·∂π/∂q·∂q/∂ξ with ∂q/∂ω = Rᵀ[m]×, ∂q/∂υ = −Rᵀ; gates: q in front, the live depth
//       at π(q) within depth_gate of q.z (visibility), |I_live − I_model| < max_residual.
#pragma OPENCL FP_CONTRACT OFF
#ifndef RIGID_WG
#define RIGID_WG 128
#endif
#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double real;
#else
typedef float real;
#endif

// Values per normal-equation system: [0, 21) upper triangle of JᵀJ row by row, [21, 27) Jᵀr,
// 27 Σ r²_icp, 28 ICP inliers, 29 Σ r²_photo (weighted), 30 photometric samples, 31 unused.
#define NV 32
// Per-level record in `stats` (real): NV sums of the last evaluated iteration, then
#define ST_ITERATIONS 32  // iterations solved
#define ST_FAILED 33      // 1 when a solve was refused (too few samples, not positive definite, NaN)
#define ST_STEP 34        // |ξ| of the last step
#define ST_XI 35          // the last ξ (6 values)
#define ST_STRIDE 48

typedef struct {
  float distance_gate_m;
  float cos_angle_gate;
  float photometric_weight;   // λ; 0 disables the term
  float photometric_depth_gate_m;
  float photometric_max_residual;
  int level;
  int pad0, pad1;
} RigidParams;

static inline void accumulate(float* acc, const float* J, float r) {
  int k = 0;
  for (int a = 0; a < 6; ++a)
    for (int b = a; b < 6; ++b) acc[k++] += J[a] * J[b];
  for (int a = 0; a < 6; ++a) acc[21 + a] += J[a] * r;
}

__kernel void rigid_reduce(__global const float4* live_vertex, __global const float4* live_normal,
                           __global const float* live_depth_m, __global const float* live_intensity,
                           __global const float* live_gradient, __constant const CameraParams* live_cam,
                           __global const float4* model_vertex, __global const float4* model_normal,
                           __global const float* model_intensity, __constant const CameraParams* model_cam,
                           __global const float* pose, __global const int* flags, const RigidParams params,
                           __local float* scratch, __global float* partials) {
  if (flags[params.level] != 0) return;  // this level converged or failed: uniform early exit
  const int lid = get_local_id(0);
  const int w = live_cam->width, h = live_cam->height;
  const int n = w * h;
  // T = [R | t], row-major 3×4.
  const float3 R0 = (float3)(pose[0], pose[1], pose[2]);
  const float3 R1 = (float3)(pose[4], pose[5], pose[6]);
  const float3 R2 = (float3)(pose[8], pose[9], pose[10]);
  const float3 tt = (float3)(pose[3], pose[7], pose[11]);
  float acc[NV];
  for (int k = 0; k < NV; ++k) acc[k] = 0.0f;
  float J[6];
  for (int i = get_global_id(0); i < n; i += get_global_size(0)) {
    // ICP: live pixel i against the model pixel it projects to.
    const float4 v = live_vertex[i];
    const float4 nl = live_normal[i];
    if (v.w > 0.0f && nl.w > 0.0f) {
      const float3 p = (float3)(dot(R0, v.xyz), dot(R1, v.xyz), dot(R2, v.xyz)) + tt;
      if (p.z > 0.0f) {
        const float2 uv = camera_project(model_cam, p);
        const int u = (int)floor(uv.x + 0.5f);
        const int vv = (int)floor(uv.y + 0.5f);
        if (u >= 0 && vv >= 0 && u < model_cam->width && vv < model_cam->height) {
          const int j = vv * model_cam->width + u;
          const float4 m = model_vertex[j];
          const float4 nm4 = model_normal[j];
          if (m.w > 0.0f && nm4.w > 0.0f) {
            const float3 nm = nm4.xyz;
            const float3 diff = p - m.xyz;
            const float3 nr = (float3)(dot(R0, nl.xyz), dot(R1, nl.xyz), dot(R2, nl.xyz));
            if (dot(diff, diff) < params.distance_gate_m * params.distance_gate_m &&
                dot(nr, nm) > params.cos_angle_gate) {
              const float r = dot(nm, diff);
              const float3 c = cross(p, nm);
              J[0] = c.x; J[1] = c.y; J[2] = c.z; J[3] = nm.x; J[4] = nm.y; J[5] = nm.z;
              accumulate(acc, J, r);
              acc[27] += r * r;
              acc[28] += 1.0f;
            }
          }
        }
      }
    }
    // Photometric: model pixel i warped into the live image.
    if (params.photometric_weight > 0.0f) {
      const float4 m = model_vertex[i];
      const float im = model_intensity[i];
      if (m.w > 0.0f && im > 0.0f) {
        const float3 d = m.xyz - tt;  // q = Rᵀ(m − t)
        const float3 q = R0 * d.x + R1 * d.y + R2 * d.z;
        if (q.z > 0.0f) {
          const float2 uv = camera_project(live_cam, q);
          const float fx0 = floor(uv.x), fy0 = floor(uv.y);
          const int x0 = (int)fx0, y0 = (int)fy0;
          if (uv.x >= 0.0f && uv.y >= 0.0f && x0 + 1 < w && y0 + 1 < h) {
            const int i00 = y0 * w + x0;
            const float a00 = live_intensity[i00], a10 = live_intensity[i00 + 1];
            const float a01 = live_intensity[i00 + w], a11 = live_intensity[i00 + w + 1];
            const int near = (int)floor(uv.y + 0.5f) * w + (int)floor(uv.x + 0.5f);
            const float dz = live_depth_m[near];
            if (a00 > 0.0f && a10 > 0.0f && a01 > 0.0f && a11 > 0.0f && dz > 0.0f &&
                fabs(dz - q.z) < params.photometric_depth_gate_m) {
              const float ax = uv.x - fx0, ay = uv.y - fy0;
              const float w00 = (1.0f - ax) * (1.0f - ay), w10 = ax * (1.0f - ay);
              const float w01 = (1.0f - ax) * ay, w11 = ax * ay;
              const float il = w00 * a00 + w10 * a10 + w01 * a01 + w11 * a11;
              const float gu = w00 * live_gradient[2 * i00] + w10 * live_gradient[2 * (i00 + 1)] +
                               w01 * live_gradient[2 * (i00 + w)] + w11 * live_gradient[2 * (i00 + w + 1)];
              const float gv = w00 * live_gradient[2 * i00 + 1] + w10 * live_gradient[2 * (i00 + 1) + 1] +
                               w01 * live_gradient[2 * (i00 + w) + 1] + w11 * live_gradient[2 * (i00 + w + 1) + 1];
              const float res = il - im;
              if (fabs(res) < params.photometric_max_residual) {
                const float lam = params.photometric_weight;
                const float iz = 1.0f / q.z;
                // a = ∇I·∂π/∂q (1×3), b = R·a.
                const float3 a = (float3)(gu * live_cam->fx * iz, gv * live_cam->fy * iz,
                                          -(gu * live_cam->fx * q.x + gv * live_cam->fy * q.y) * iz * iz);
                const float3 b = (float3)(dot(R0, a), dot(R1, a), dot(R2, a));
                const float3 c = cross(b, m.xyz);
                J[0] = lam * c.x; J[1] = lam * c.y; J[2] = lam * c.z;
                J[3] = -lam * b.x; J[4] = -lam * b.y; J[5] = -lam * b.z;
                const float r = lam * res;
                accumulate(acc, J, r);
                acc[29] += r * r;
                acc[30] += 1.0f;
              }
            }
          }
        }
      }
    }
  }
  // Work-group tree reduction, value-major so neighbouring work-items touch neighbouring words.
  for (int k = 0; k < NV; ++k) scratch[k * RIGID_WG + lid] = acc[k];
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int s = RIGID_WG / 2; s > 0; s >>= 1) {
    if (lid < s)
      for (int k = 0; k < NV; ++k) scratch[k * RIGID_WG + lid] += scratch[k * RIGID_WG + lid + s];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  if (lid < NV) partials[get_group_id(0) * NV + lid] = scratch[lid * RIGID_WG];
}

// One work-item per value: the sum over the work-group partials, in `real`.
__kernel void rigid_sum_partials(__global const float* partials, const int groups, __global const int* flags,
                                 const int level, __global real* sums) {
  const int k = get_global_id(0);
  if (k >= NV || flags[level] != 0) return;
  real s = 0;
  for (int g = 0; g < groups; ++g) s += (real)partials[g * NV + k];
  sums[k] = s;
}

// One work-item: (JᵀJ + λI) ξ = −Jᵀr with λ = damping · trace(JᵀJ)/6 (Levenberg, scaled so it does
// not depend on units), by Cholesky; then T ← exp(ξ)·T with the full SE(3) exponential. Refuses
// (no update, ST_FAILED = 1, the level stops) when there are fewer than min_samples residuals, the
// matrix is not positive definite or the step is not finite. Marks the level converged
// (flags[level] = 1) when |ξ| < convergence_eps.
__kernel void rigid_solve(__global const real* sums, __global real* state, __global float* pose,
                          __global int* flags, const int level, const float damping,
                          const float convergence_eps, const int min_samples, __global real* stats) {
  if (get_global_id(0) != 0 || flags[level] != 0) return;
  __global real* st = stats + level * ST_STRIDE;
  for (int k = 0; k < NV; ++k) st[k] = sums[k];
  real A[6][6];
  real b[6];
  int k = 0;
  for (int r = 0; r < 6; ++r)
    for (int c = r; c < 6; ++c) {
      A[r][c] = sums[k];
      A[c][r] = sums[k];
      ++k;
    }
  for (int r = 0; r < 6; ++r) b[r] = -sums[21 + r];
  real trace = 0;
  for (int r = 0; r < 6; ++r) trace += A[r][r];
  const int samples = (int)(sums[28] + sums[30]);
  if (samples < min_samples || !(trace > 0) || !isfinite(trace)) {
    st[ST_FAILED] = 1;
    flags[level] = 2;
    return;
  }
  const real lam = (real)damping * trace / 6;
  for (int r = 0; r < 6; ++r) A[r][r] += lam;
  // Cholesky A = L Lᵀ in place (lower triangle).
  for (int j = 0; j < 6; ++j) {
    real d = A[j][j];
    for (int q = 0; q < j; ++q) d -= A[j][q] * A[j][q];
    if (!(d > trace * (real)1e-12)) {
      st[ST_FAILED] = 1;
      flags[level] = 2;
      return;
    }
    const real l = sqrt(d);
    A[j][j] = l;
    for (int i = j + 1; i < 6; ++i) {
      real s = A[i][j];
      for (int q = 0; q < j; ++q) s -= A[i][q] * A[j][q];
      A[i][j] = s / l;
    }
  }
  real y[6], x[6];
  for (int i = 0; i < 6; ++i) {
    real s = b[i];
    for (int q = 0; q < i; ++q) s -= A[i][q] * y[q];
    y[i] = s / A[i][i];
  }
  for (int i = 5; i >= 0; --i) {
    real s = y[i];
    for (int q = i + 1; q < 6; ++q) s -= A[q][i] * x[q];
    x[i] = s / A[i][i];
  }
  real step2 = 0;
  for (int i = 0; i < 6; ++i) step2 += x[i] * x[i];
  if (!isfinite(step2)) {
    st[ST_FAILED] = 1;
    flags[level] = 2;
    return;
  }
  for (int i = 0; i < 6; ++i) st[ST_XI + i] = x[i];
  st[ST_STEP] = sqrt(step2);
  st[ST_ITERATIONS] += 1;
  // exp(ξ): R_inc = I + a[ω]× + b[ω]×², V = I + b[ω]× + c[ω]×², with a = sinθ/θ,
  // b = (1 − cosθ)/θ², c = (θ − sinθ)/θ³ (series near 0).
  const real wx = x[0], wy = x[1], wz = x[2];
  const real th2 = wx * wx + wy * wy + wz * wz;
  const real th = sqrt(th2);
  real ca, cb, cc;
  if (th < (real)1e-4) {
    ca = 1 - th2 / 6;
    cb = (real)0.5 - th2 / 24;
    cc = (real)(1.0 / 6.0) - th2 / 120;
  } else {
    ca = sin(th) / th;
    cb = (1 - cos(th)) / th2;
    cc = (th - sin(th)) / (th2 * th);
  }
  const real W[3][3] = {{0, -wz, wy}, {wz, 0, -wx}, {-wy, wx, 0}};
  real W2[3][3];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) W2[r][c] = W[r][0] * W[0][c] + W[r][1] * W[1][c] + W[r][2] * W[2][c];
  real Ri[3][3], V[3][3];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) {
      const real id = r == c ? 1 : 0;
      Ri[r][c] = id + ca * W[r][c] + cb * W2[r][c];
      V[r][c] = id + cb * W[r][c] + cc * W2[r][c];
    }
  real ti[3];
  for (int r = 0; r < 3; ++r) ti[r] = V[r][0] * x[3] + V[r][1] * x[4] + V[r][2] * x[5];
  real T[3][4];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) T[r][c] = state[r * 4 + c];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) {
      real s = Ri[r][0] * T[0][c] + Ri[r][1] * T[1][c] + Ri[r][2] * T[2][c];
      if (c == 3) s += ti[r];
      state[r * 4 + c] = s;
      pose[r * 4 + c] = (float)s;
    }
  }
  if (sqrt(step2) < convergence_eps) flags[level] = 1;
}
