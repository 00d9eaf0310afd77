// The 2.5D detail layer (algorithm.md §13; host side fusion/detail_layer.h):
//   detail_zbuffer    the coarse mesh's vertices z-buffered into the view: d̄ per pixel
//   detail_allocate   one ray per pixel with a coarse hit, slots from an atomic counter
//   detail_update     resample the previous layer through the pixel's motion, fuse the depth
//   detail_extract    the first +→− zero crossing per ray: the detail depth map
//   detail_offsets    per coarse vertex and view: the normal offset to the detail surface
// A ray's samples sit at z_j = d̄ + (j − c)·Δ along the optical axis, c = (S − 1)/2; samples are
// 2 floats (tsdf, weight), tsdf in [−1, 1] of the truncation μ, weight 0 = never observed.
// Node layout (host twin fusion::WarpNodeRows): 4 float4 per node, (R row 0 | g.x),
// (R row 1 | g.y), (R row 2 | g.z), (t | 0).

static inline float3 dl_apply(float4 r0, float4 r1, float4 r2, float3 p) {
  return (float3)(dot(r0.xyz, p) + r0.w, dot(r1.xyz, p) + r1.w, dot(r2.xyz, p) + r2.w);
}
static inline float3 dl_rotate(float4 r0, float4 r1, float4 r2, float3 p) {
  return (float3)(dot(r0.xyz, p), dot(r1.xyz, p), dot(r2.xyz, p));
}

// Σ_k w_k T_k⁻¹(u) / Σ w_k with T_k(x) = R_k (x − g_k) + g_k + t_k, so T_k⁻¹(y) = R_kᵀ(y − g_k − t_k) + g_k.
static inline float3 dl_inverse_blend(__global const float4* nodes, int4 ids, float4 w, float3 u) {
  const int id[4] = {ids.x, ids.y, ids.z, ids.w};
  const float ws[4] = {w.x, w.y, w.z, w.w};
  float3 acc = (float3)(0.0f);
  float total = 0.0f;
  for (int s = 0; s < 4; ++s) {
    if (id[s] < 0 || !(ws[s] > 0.0f)) continue;
    const int k = id[s];
    const float4 r0 = nodes[4 * k], r1 = nodes[4 * k + 1], r2 = nodes[4 * k + 2], t = nodes[4 * k + 3];
    const float3 g = (float3)(r0.w, r1.w, r2.w);
    const float3 e = u - g - t.xyz;
    acc += ws[s] * (r0.xyz * e.x + r1.xyz * e.y + r2.xyz * e.z + g);
    total += ws[s];
  }
  return total > 0.0f ? acc / total : u;
}

// Σ_k w_k T_k(v) / Σ w_k.
static inline float3 dl_forward_blend(__global const float4* nodes, int4 ids, float4 w, float3 v) {
  const int id[4] = {ids.x, ids.y, ids.z, ids.w};
  const float ws[4] = {w.x, w.y, w.z, w.w};
  float3 acc = (float3)(0.0f);
  float total = 0.0f;
  for (int s = 0; s < 4; ++s) {
    if (id[s] < 0 || !(ws[s] > 0.0f)) continue;
    const int k = id[s];
    const float4 r0 = nodes[4 * k], r1 = nodes[4 * k + 1], r2 = nodes[4 * k + 2], t = nodes[4 * k + 3];
    const float3 g = (float3)(r0.w, r1.w, r2.w);
    acc += ws[s] * (dl_rotate(r0, r1, r2, v - g) + g + t.xyz);
    total += ws[s];
  }
  return total > 0.0f ? acc / total : v;
}

#define ZBUF_EMPTY 0xFFFFFFFFu

// The nearest front-facing coarse vertex per pixel, splatted over (2·splat_px + 1)² pixels: 32-bit
// atomic_min on the float bits of z (positive floats order like their bits). zbuf starts at
// ZBUF_EMPTY.
__kernel void detail_zbuffer(__global const float4* vertices, __global const float4* normals, const int num_vertices,
                             __constant const CameraParams* cam, const float4 dw0, const float4 dw1, const float4 dw2,
                             const int splat_px, __global uint* zbuf) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  const float3 pc = dl_apply(dw0, dw1, dw2, vertices[i].xyz);
  if (!(pc.z > 0.0f)) return;
  if (!(dot(dl_rotate(dw0, dw1, dw2, normals[i].xyz), pc) < 0.0f)) return;
  const float2 uv = camera_project(cam, pc);
  const int u = (int)floor(uv.x + 0.5f), w = (int)floor(uv.y + 0.5f);
  const uint z = as_uint(pc.z);
  for (int dy = -splat_px; dy <= splat_px; ++dy)
    for (int dx = -splat_px; dx <= splat_px; ++dx) {
      const int x = u + dx, y = w + dy;
      if (x < 0 || y < 0 || x >= cam->width || y >= cam->height) continue;
      const int pix = y * cam->width + x;
      if (z < zbuf[pix]) atomic_min(&zbuf[pix], z);  // test first: values only decrease
    }
}

static inline float dl_zbuf_depth(uint zb) { return zb == ZBUF_EMPTY ? 0.0f : as_float(zb); }

// Pixel pix gets a ray when the coarse mesh covers it (d̄ from the z-buffer). A slot at or past
// `capacity` is not written (the counter's excess is the overflow the host reports).
__kernel void detail_allocate(__global const uint* zbuf, const int num_pixels, const int capacity,
                              __global int* counters, const int counter_slot, __global int* ray_of_pixel,
                              __global float* ray_depth, __global int* ray_pixel) {
  const int pix = get_global_id(0);
  if (pix >= num_pixels) return;
  const float dbar = dl_zbuf_depth(zbuf[pix]);
  int slot = -1;
  if (dbar > 0.0f) {
    slot = atomic_inc(&counters[counter_slot]);
    if (slot >= capacity) {
      slot = -1;
    } else {
      ray_depth[slot] = dbar;
      ray_pixel[slot] = pix;
    }
  }
  ray_of_pixel[pix] = slot;
}

// The previous layer's (tsdf, weight) at camera point q (previous frame), bilinear over the four
// pixels around q's projection and linear along each ray; weight 0 when no ray covers q.
static inline float2 dl_sample_previous(__constant const CameraParams* cam, float3 q,
                                        __global const int* prev_ray_of_pixel, __global const float* prev_ray_depth,
                                        __global const float* prev_samples, int S, float spacing) {
  if (!(q.z > 0.0f)) return (float2)(0.0f);
  const float2 uv = camera_project(cam, q);
  const float x0f = floor(uv.x), y0f = floor(uv.y);
  const int x0 = (int)x0f, y0 = (int)y0f;
  const float ax = uv.x - x0f, ay = uv.y - y0f;
  const float c = 0.5f * (float)(S - 1);
  float sum_wt = 0.0f, sum_w = 0.0f, sum_b = 0.0f;
  for (int dy = 0; dy <= 1; ++dy) {
    for (int dx = 0; dx <= 1; ++dx) {
      const int x = x0 + dx, y = y0 + dy;
      if (x < 0 || y < 0 || x >= cam->width || y >= cam->height) continue;
      const int r = prev_ray_of_pixel[y * cam->width + x];
      if (r < 0) continue;
      const float b = (dx ? ax : 1.0f - ax) * (dy ? ay : 1.0f - ay);
      const float f = (q.z - prev_ray_depth[r]) / spacing + c;
      if (!(f >= 0.0f && f <= (float)(S - 1))) continue;
      const int i0 = min((int)floor(f), S - 2);
      const float a = f - (float)i0;
      const float t0 = prev_samples[2 * (r * S + i0)], w0 = prev_samples[2 * (r * S + i0) + 1];
      const float t1 = prev_samples[2 * (r * S + i0 + 1)], w1 = prev_samples[2 * (r * S + i0) + 3];
      float t, w;
      if (w0 > 0.0f && w1 > 0.0f) {
        t = t0 + a * (t1 - t0);
        w = w0 + a * (w1 - w0);
      } else if (a < 0.5f ? w0 > 0.0f : w1 > 0.0f) {
        t = a < 0.5f ? t0 : t1;
        w = a < 0.5f ? w0 : w1;
      } else {
        continue;
      }
      sum_wt += b * w * t;
      sum_w += b * w;
      sum_b += b;
    }
  }
  if (!(sum_w > 0.0f)) return (float2)(0.0f);
  return (float2)(sum_wt / sum_w, sum_w / sum_b);
}

// One work-item per pool slot; slots past this view's count return. have_previous = 0: no resampling (a fresh layer);
// require_skin = 1: fuse only pixels skinned to the warped key surface.
//   gi*: rows of the current global rigid transform's inverse; gp*: the previous one's rows;
//   wd*: world_T_depth; dw*: depth_T_world (the sensor does not move between frames).
__kernel void detail_update(__global const int* ray_pixel, __global const float* ray_depth,
                            __global const int* counters, const int counter_slot, const int capacity,
                            __constant const CameraParams* cam, const float4 wd0, const float4 wd1, const float4 wd2,
                            const float4 dw0, const float4 dw1, const float4 dw2, __global const float* depth_m,
                            __global const float4* normal, const int have_previous,
                            __global const int* prev_ray_of_pixel, __global const float* prev_ray_depth,
                            __global const float* prev_samples, __global const int4* pixel_nodes,
                            __global const float4* pixel_weights, __global const float4* nodes_current,
                            __global const float4* nodes_previous, const float4 gi0, const float4 gi1,
                            const float4 gi2, const float4 gp0, const float4 gp1, const float4 gp2, const int S,
                            const float spacing, const float mu, const float max_weight, const float min_incidence,
                            const int require_skin, __global float* samples) {
  const int r = get_global_id(0);
  if (r >= min(counters[counter_slot], capacity)) return;  // launched over the pool: no host read of the count
  const int pix = ray_pixel[r];
  const float u = (float)(pix % cam->width), v = (float)(pix / cam->width);
  const float dbar = ray_depth[r];
  const float c = 0.5f * (float)(S - 1);
  const float half_range = c * spacing;
  int4 ids = (int4)(-1);
  float4 ws = (float4)(0.0f);
  if (require_skin) {  // without motion the skinning buffers are placeholders and are not read
    ids = pixel_nodes[pix];
    ws = pixel_weights[pix];
  }
  const bool skinned = ids.x >= 0;

  // The map of this frame's camera points back to the previous frame's: affine for a fixed
  // skinning, so the two ends of the ray give every sample.
  float3 q0 = (float3)(0.0f), q1 = (float3)(0.0f);
  const bool resample = have_previous && skinned;
  if (resample) {
    const float3 p0 = camera_unproject(cam, u, v, dbar - half_range);
    const float3 p1 = camera_unproject(cam, u, v, dbar + half_range);
    const float3 y0 = dl_apply(wd0, wd1, wd2, p0), y1 = dl_apply(wd0, wd1, wd2, p1);
    const float3 k0 = dl_inverse_blend(nodes_current, ids, ws, dl_apply(gi0, gi1, gi2, y0));
    const float3 k1 = dl_inverse_blend(nodes_current, ids, ws, dl_apply(gi0, gi1, gi2, y1));
    const float3 x0 = dl_apply(gp0, gp1, gp2, dl_forward_blend(nodes_previous, ids, ws, k0));
    const float3 x1 = dl_apply(gp0, gp1, gp2, dl_forward_blend(nodes_previous, ids, ws, k1));
    q0 = dl_apply(dw0, dw1, dw2, x0);
    q1 = dl_apply(dw0, dw1, dw2, x1);
  }

  // The measurement: on the coarse surface's layer and facing the camera.
  const float d = depth_m[pix];
  float w_obs = 0.0f;
  if (d > 0.0f && fabs(d - dbar) <= half_range && (skinned || !require_skin)) {
    const float4 n = normal[pix];
    if (n.w != 0.0f) {
      const float3 ray = normalize(camera_unproject(cam, u, v, 1.0f));
      const float incidence = -dot(n.xyz, ray);
      if (incidence >= min_incidence) w_obs = incidence;
    }
  }

  for (int j = 0; j < S; ++j) {
    float2 tw = (float2)(0.0f);
    if (resample) {
      const float3 q = q0 + (q1 - q0) * ((float)j / (float)(S - 1));
      tw = dl_sample_previous(cam, q, prev_ray_of_pixel, prev_ray_depth, prev_samples, S, spacing);
    }
    if (w_obs > 0.0f) {
      const float z = dbar + ((float)j - c) * spacing;
      const float sdf = d - z;
      if (sdf >= -mu) {
        const float t_obs = fmin(1.0f, sdf / mu);
        const float total = tw.y + w_obs;
        tw.x = (tw.x * tw.y + t_obs * w_obs) / total;
        tw.y = fmin(total, max_weight);
      }
    }
    samples[2 * (r * S + j)] = tw.x;
    samples[2 * (r * S + j) + 1] = tw.y;
  }
}

// Per pixel: the first +→− crossing between neighbouring samples both observed ≥ min_weight.
__kernel void detail_extract(__global const int* ray_of_pixel, __global const float* ray_depth,
                             __global const float* samples, const int num_pixels, const int S, const float spacing,
                             const float min_weight, __global float* detail_depth) {
  const int pix = get_global_id(0);
  if (pix >= num_pixels) return;
  const int r = ray_of_pixel[pix];
  float out = 0.0f;
  if (r >= 0) {
    const float c = 0.5f * (float)(S - 1);
    for (int j = 0; j + 1 < S; ++j) {
      const float t0 = samples[2 * (r * S + j)], w0 = samples[2 * (r * S + j) + 1];
      const float t1 = samples[2 * (r * S + j) + 2], w1 = samples[2 * (r * S + j) + 3];
      if (!(w0 >= min_weight && w1 >= min_weight)) continue;
      if (t0 > 0.0f && t1 <= 0.0f) {
        out = ray_depth[r] + ((float)j - c + t0 / (t0 - t1)) * spacing;
        break;
      }
    }
  }
  detail_depth[pix] = out;
}

// One view: adds (w h, w) per coarse vertex (world frame) that this view sees frontally, away from
// edges, with a detail surface on its ray within max_offset of it along the normal.
__kernel void detail_offsets(__global const float4* vertices, __global const float4* normals, const int num_vertices,
                             __constant const CameraParams* cam, const float4 dw0, const float4 dw1, const float4 dw2,
                             __global const uint* zbuf, __global const float* detail_depth,
                             const float normal_exponent, const float min_normal_dot, const float visibility_m,
                             const float max_offset_m, const int edge_radius_px, const float edge_step_m,
                             __global float2* acc) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  const float3 pc = dl_apply(dw0, dw1, dw2, vertices[i].xyz);
  if (!(pc.z > 0.0f)) return;
  const float3 nc = dl_rotate(dw0, dw1, dw2, normals[i].xyz);
  const float ndot = -dot(nc, normalize(pc));
  if (!(ndot >= min_normal_dot)) return;
  const float2 uv = camera_project(cam, pc);
  const int ui = (int)floor(uv.x + 0.5f), vi = (int)floor(uv.y + 0.5f);
  if (ui - edge_radius_px < 0 || vi - edge_radius_px < 0 || ui + edge_radius_px >= cam->width ||
      vi + edge_radius_px >= cam->height)
    return;
  const float centre = dl_zbuf_depth(zbuf[vi * cam->width + ui]);
  if (!(centre > 0.0f) || !(fabs(centre - pc.z) <= visibility_m)) return;  // occluded or not covered
  for (int dy = -edge_radius_px; dy <= edge_radius_px; ++dy)
    for (int dx = -edge_radius_px; dx <= edge_radius_px; ++dx) {
      const float nb = dl_zbuf_depth(zbuf[(vi + dy) * cam->width + ui + dx]);
      if (!(nb > 0.0f) || !(fabs(nb - centre) <= edge_step_m)) return;  // silhouette or occlusion edge
    }
  const float x0f = floor(uv.x), y0f = floor(uv.y);
  const int x0 = (int)x0f, y0 = (int)y0f;
  if (x0 < 0 || y0 < 0 || x0 + 1 >= cam->width || y0 + 1 >= cam->height) return;
  const float ax = uv.x - x0f, ay = uv.y - y0f;
  const float z00 = detail_depth[y0 * cam->width + x0], z10 = detail_depth[y0 * cam->width + x0 + 1];
  const float z01 = detail_depth[(y0 + 1) * cam->width + x0], z11 = detail_depth[(y0 + 1) * cam->width + x0 + 1];
  if (!(z00 > 0.0f && z10 > 0.0f && z01 > 0.0f && z11 > 0.0f)) return;
  const float zs = (1.0f - ay) * ((1.0f - ax) * z00 + ax * z10) + ay * ((1.0f - ax) * z01 + ax * z11);
  const float3 q = pc * (zs / pc.z);  // the detail surface on the vertex's viewing ray
  const float h = dot(q - pc, nc);
  if (!(fabs(h) <= max_offset_m)) return;
  const float w = pow(ndot, normal_exponent);
  float2 a = acc[i];
  a.x += w * h;
  a.y += w;
  acc[i] = a;
}
