// Learned correspondence embedding on the device (solver/learned_embedding_device.cc, issue #11):
//   learned_features  one work-item per sample: the rotation-invariant shell histograms of
//                     solver/learned_features.h over the sample's neighbours (CSR lists built on
//                     the host from the same grid, so the visiting order matches the host).
//   learned_embed     one work-item per sample: y = W lift(x̂) + bias, x̂ = (x − mean) ⊙ inv_std,
//                     lift = √(2/D) cos(Ω x̂ + b) (kind 2, fourier; float8 blocks) or x̂ (kind 1,
//                     linear), then descriptor_weight · x̂ when descriptor_weight > 0 (match_dim
//                     columns). The host lays Ω and W out for it (solver/learned_embedding_device.cc).
// LEARNED_MAX_FEATURES bounds shells · (3 · bins + 1); LEARNED_MAX_OUT the embedding dimension.
#pragma OPENCL FP_CONTRACT OFF
#define LEARNED_MAX_FEATURES 64
#define LEARNED_MAX_OUT 64

static inline void soft_bin(float v, int bins, float* h) {
  const float x = clamp((v + 1.0f) * 0.5f * (float)bins - 0.5f, 0.0f, (float)(bins - 1));
  const int i = min(bins - 1, (int)x);
  const float f = x - (float)i;
  h[i] += 1.0f - f;
  if (i + 1 < bins) h[i + 1] += f;
}

__kernel void learned_features(__global const float4* points, __global const float4* normals,
                               __global const int* offsets, __global const int* neighbours, int n, float radius_m,
                               int shells, int bins, __global float* features) {
  const int i = get_global_id(0);
  if (i >= n) return;
  const int per_shell = 3 * bins + 1;
  const int dim = shells * per_shell;
  float h[LEARNED_MAX_FEATURES];
  float count[8];
  for (int k = 0; k < dim; ++k) h[k] = 0.0f;
  for (int s = 0; s < shells; ++s) count[s] = 0.0f;
  const float3 p = points[i].xyz, np = normals[i].xyz;
  int total = 0;
  for (int e = offsets[i]; e < offsets[i + 1]; ++e) {
    const int j = neighbours[e];
    const float3 d = points[j].xyz - p;
    const float r = sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
    if (j == i || !(r > 1e-6f)) continue;
    const int s = min(shells - 1, (int)(r / radius_m * (float)shells));
    const float3 u = d / r;
    const float3 nq = normals[j].xyz;
    float* shell = h + s * per_shell;
    soft_bin(u.x * np.x + u.y * np.y + u.z * np.z, bins, shell);
    soft_bin(np.x * nq.x + np.y * nq.y + np.z * nq.z, bins, shell + bins);
    soft_bin(nq.x * u.x + nq.y * u.y + nq.z * u.z, bins, shell + 2 * bins);
    count[s] += 1.0f;
    ++total;
  }
  for (int s = 0; s < shells; ++s) {
    float* shell = h + s * per_shell;
    if (count[s] > 0.0f)
      for (int b = 0; b < 3 * bins; ++b) shell[b] /= count[s];
    shell[3 * bins] = total > 0 ? count[s] / (float)total : 0.0f;
  }
  for (int k = 0; k < dim; ++k) features[(size_t)i * dim + k] = h[k];
}

__kernel void learned_embed(__global const float* features, int n, int in_dim, int kind, int lifted_dim,
                            int out_dim, __global const float* mean, __global const float* inv_std,
                            __global const float* omega_t, __global const float* phase,
                            __global const float* weights, __global const float* bias, float scale,
                            float descriptor_weight, int match_dim, __global float* embedding) {
  const int i = get_global_id(0);
  if (i >= n) return;
  float xs[LEARNED_MAX_FEATURES];
  float y[LEARNED_MAX_OUT];
  for (int k = 0; k < in_dim; ++k) xs[k] = (features[(size_t)i * in_dim + k] - mean[k]) * inv_std[k];
  for (int o = 0; o < out_dim; ++o) y[o] = bias[o];
  if (kind == 2) {
    // Eight lifted features at a time as float8 (lifted_dim is padded to a multiple of 8 with zero
    // weights): omega_t is in_dim × lifted_dim, weights out_dim × lifted_dim, both row-major, so
    // each block is one aligned vload8 and the SIMD lanes do the eight dot products and cosines.
    const int blocks = lifted_dim / 8;
    for (int b = 0; b < blocks; ++b) {
      float8 a = vload8(b, phase);
      for (int k = 0; k < in_dim; ++k) a += vload8((size_t)k * blocks + b, omega_t) * xs[k];
      const float8 z = scale * cos(a);
      for (int o = 0; o < out_dim; ++o) {
        const float8 w = vload8((size_t)o * blocks + b, weights);
        y[o] += dot(w.lo, z.lo) + dot(w.hi, z.hi);
      }
    }
  } else {
    for (int j = 0; j < lifted_dim; ++j)
      for (int o = 0; o < out_dim; ++o) y[o] += weights[(size_t)o * lifted_dim + j] * xs[j];
  }
  for (int o = 0; o < out_dim; ++o) embedding[(size_t)i * match_dim + o] = y[o];
  if (descriptor_weight > 0.0f)
    for (int k = 0; k < in_dim; ++k) embedding[(size_t)i * match_dim + out_dim + k] = descriptor_weight * xs[k];
}
