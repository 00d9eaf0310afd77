// Non-rigid fusion through the embedded-deformation warp (algorithm.md §8, §10.2–§10.4, §11),
// launched by fusion/warp_volume.cc. Per frame, after the key→data solve:
//   warp_nodes                        warped node positions ĝ_k = G (g_k + t_k)
//   vertex_residuals (once per view)  §8 alignment residual of each warped key vertex
//   zbuffer_depth, zbuffer_index, skin_pixels (once per view)
//                                     §10.3 pixel skinning: the warped key mesh z-buffered per view
//   warp_key_voxels                   each key voxel skinned (Euclidean, key space) and warped
//   fuse_key_view (once per view)     §10.2 fusion into the key volume under the same-surface test
//   warp_cubes (modes 0, 1, 2)        §11 key cubes rasterised into the data volume: allocate,
//                                     vote (64-bit atomic min on |d| then cube id), write the winner
// Layout and hash helpers: tsdf_common.clh. Node layout (host twin fusion::WarpNodeRows): 4 float4
// per node, (R row 0 | g.x), (R row 1 | g.y), (R row 2 | g.z), (t | 0).
#pragma OPENCL EXTENSION cl_khr_int64_extended_atomics : enable

#define NO_RESIDUAL 2.0f  // vertex_residuals: "no view saw this vertex"

static inline float3 rows_apply(float4 r0, float4 r1, float4 r2, float3 p) {
  return (float3)(dot(r0.xyz, p) + r0.w, dot(r1.xyz, p) + r1.w, dot(r2.xyz, p) + r2.w);
}
static inline float3 rows_rotate(float4 r0, float4 r1, float4 r2, float3 p) {
  return (float3)(dot(r0.xyz, p), dot(r1.xyz, p), dot(r2.xyz, p));
}

// One node's transform of key point x: R_k (x − g_k) + g_k + t_k.
static inline float3 node_apply(__global const float4* nodes, int k, float3 x) {
  const float4 r0 = nodes[4 * k], r1 = nodes[4 * k + 1], r2 = nodes[4 * k + 2], t = nodes[4 * k + 3];
  const float3 g = (float3)(r0.w, r1.w, r2.w);
  return rows_rotate(r0, r1, r2, x - g) + g + t.xyz;
}
static inline float3 node_rotate(__global const float4* nodes, int k, float3 n) {
  return rows_rotate(nodes[4 * k], nodes[4 * k + 1], nodes[4 * k + 2], n);
}
static inline float3 node_position(__global const float4* nodes, int k) {
  return (float3)(nodes[4 * k].w, nodes[4 * k + 1].w, nodes[4 * k + 2].w);
}

// Euclidean skinning of key-space point x (solver::SkinPoints' rule): the ≤ 4 nearest of the
// candidate nodes cand[begin, end) within sqrt(radius2), slots ordered by distance, weights
// exp(−d²/(2σ²)) normalised. Returns the number of used slots (0: unskinned).
static inline int skin_point(__global const float4* nodes, __global const int* cand, int begin, int end, float3 x,
                             float radius2, float inv_two_sigma2, int4* ids_out, float4* w_out) {
  int ids[4] = {-1, -1, -1, -1};
  float d2s[4] = {INFINITY, INFINITY, INFINITY, INFINITY};
  for (int c = begin; c < end; ++c) {
    const int k = cand[c];
    const float3 d = x - node_position(nodes, k);
    const float d2 = dot(d, d);
    if (!(d2 <= radius2) || !(d2 < d2s[3])) continue;
    int s = 3;
    while (s > 0 && (d2 < d2s[s - 1] || (d2 == d2s[s - 1] && k < ids[s - 1]))) {
      d2s[s] = d2s[s - 1];
      ids[s] = ids[s - 1];
      --s;
    }
    d2s[s] = d2;
    ids[s] = k;
  }
  float w[4] = {0.0f, 0.0f, 0.0f, 0.0f};
  float total = 0.0f;
  int used = 0;
  for (int s = 0; s < 4; ++s) {
    if (ids[s] < 0) continue;
    w[s] = exp(-d2s[s] * inv_two_sigma2);
    total += w[s];
    ++used;
  }
  if (used > 0 && total > 0.0f) {
    for (int s = 0; s < 4; ++s) w[s] /= total;
  }
  *ids_out = (int4)(ids[0], ids[1], ids[2], ids[3]);
  *w_out = (float4)(w[0], w[1], w[2], w[3]);
  return used;
}

// Warped position and (optionally) rotated normal of a skinned key point, before the global part.
static inline float3 blend_warp(__global const float4* nodes, int4 ids, float4 w, float3 x) {
  float3 p = (float3)(0.0f, 0.0f, 0.0f);
  if (ids.x >= 0) p += w.x * node_apply(nodes, ids.x, x);
  if (ids.y >= 0) p += w.y * node_apply(nodes, ids.y, x);
  if (ids.z >= 0) p += w.z * node_apply(nodes, ids.z, x);
  if (ids.w >= 0) p += w.w * node_apply(nodes, ids.w, x);
  return p;
}
static inline float3 blend_rotate(__global const float4* nodes, int4 ids, float4 w, float3 n) {
  float3 r = (float3)(0.0f, 0.0f, 0.0f);
  if (ids.x >= 0) r += w.x * node_rotate(nodes, ids.x, n);
  if (ids.y >= 0) r += w.y * node_rotate(nodes, ids.y, n);
  if (ids.z >= 0) r += w.z * node_rotate(nodes, ids.z, n);
  if (ids.w >= 0) r += w.w * node_rotate(nodes, ids.w, n);
  return r;
}

// ĝ_k = G (g_k + t_k), one work-item per node.
__kernel void warp_nodes(__global const float4* nodes, const float4 g0, const float4 g1, const float4 g2,
                         const int num_nodes, __global float4* warped) {
  const int k = get_global_id(0);
  if (k >= num_nodes) return;
  warped[k] = (float4)(rows_apply(g0, g1, g2, node_position(nodes, k) + nodes[4 * k + 3].xyz), 0.0f);
}

// §8, projective form, one work-item per warped key vertex, once per view (views in order; the
// buffer starts at NO_RESIDUAL). A view sees vertex ṽ (world) with normal ñ when ṽ is in front of
// the camera, projects inside the image onto a valid depth d, faces the camera (ñ·ray < 0) and is
// not occluded (d ≥ z − μ). Its residual there is 1 when ṽ lies in front of the observed surface
// (d > z + μ: free space) or the normals disagree (n_d·ñ ≤ normal_min), else
// min(1, |n_d·(p − ṽ)| / μ), p the pixel's data point. residual[i] keeps the minimum over views.
__kernel void vertex_residuals(__global const float4* warped_vertices, __global const float4* warped_normals,
                               const int num_vertices, __global const float* depth_m,
                               __global const float4* normal_map, __constant const CameraParams* cam,
                               const float4 dw0, const float4 dw1, const float4 dw2,  // depth_T_world
                               const float4 wd0, const float4 wd1, const float4 wd2,  // world_T_depth
                               const float mu, const float normal_min, __global float* residual) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  const float3 v = warped_vertices[i].xyz;
  const float3 pc = rows_apply(dw0, dw1, dw2, v);
  if (!(pc.z > 0.0f)) return;
  const int u = (int)floor(cam->fx * pc.x / pc.z + cam->cx + 0.5f);
  const int w = (int)floor(cam->fy * pc.y / pc.z + cam->cy + 0.5f);
  if (u < 0 || w < 0 || u >= cam->width || w >= cam->height) return;
  const int pix = w * cam->width + u;
  const float d = depth_m[pix];
  const float4 nd4 = normal_map[pix];
  if (!(d > 0.0f) || nd4.w == 0.0f) return;
  const float3 nc = rows_rotate(dw0, dw1, dw2, warped_normals[i].xyz);
  if (!(dot(nc, pc) < 0.0f)) return;  // back-facing in this view
  if (d < pc.z - mu) return;          // occluded
  float r = 1.0f;
  if (d <= pc.z + mu) {
    const float3 nd = nd4.xyz;  // camera frame
    if (dot(nd, nc) > normal_min) {
      const float3 p = (float3)((u - cam->cx) * d / cam->fx, (w - cam->cy) * d / cam->fy, d);
      r = fmin(1.0f, fabs(dot(nd, p - pc)) / mu);
    }
  }
  residual[i] = fmin(residual[i], r);
}

// §10.3 step 1, one work-item per warped key vertex, once per view: the vertex's depth z (as uint
// bits of a positive float, which order like the floats) goes to every pixel of its
// (2·splat_px + 1)² footprint with atomic_min. zbuf starts at 0xFFFFFFFF. Back-facing vertices
// are skipped.
__kernel void zbuffer_depth(__global const float4* warped_vertices, __global const float4* warped_normals,
                            const int num_vertices, __constant const CameraParams* cam, const float4 dw0,
                            const float4 dw1, const float4 dw2, const int splat_px, __global uint* zbuf) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  const float3 pc = rows_apply(dw0, dw1, dw2, warped_vertices[i].xyz);
  if (!(pc.z > 0.0f)) return;
  const float3 nc = rows_rotate(dw0, dw1, dw2, warped_normals[i].xyz);
  if (!(dot(nc, pc) < 0.0f)) return;
  const int u = (int)floor(cam->fx * pc.x / pc.z + cam->cx + 0.5f);
  const int w = (int)floor(cam->fy * pc.y / pc.z + cam->cy + 0.5f);
  const uint z = as_uint(pc.z);
  for (int dy = -splat_px; dy <= splat_px; ++dy) {
    for (int dx = -splat_px; dx <= splat_px; ++dx) {
      const int x = u + dx, y = w + dy;
      if (x < 0 || y < 0 || x >= cam->width || y >= cam->height) continue;
      const int pix = y * cam->width + x;
      if (z < zbuf[pix]) atomic_min(&zbuf[pix], z);  // test first: values only decrease
    }
  }
}

// §10.3 step 2: the same footprints; a vertex whose z won the pixel offers its index (atomic_min,
// so ties go to the lowest index and the result is independent of work-item order). zidx starts
// at 0x7FFFFFFF.
__kernel void zbuffer_index(__global const float4* warped_vertices, __global const float4* warped_normals,
                            const int num_vertices, __constant const CameraParams* cam, const float4 dw0,
                            const float4 dw1, const float4 dw2, const int splat_px, __global const uint* zbuf,
                            __global int* zidx) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  const float3 pc = rows_apply(dw0, dw1, dw2, warped_vertices[i].xyz);
  if (!(pc.z > 0.0f)) return;
  const float3 nc = rows_rotate(dw0, dw1, dw2, warped_normals[i].xyz);
  if (!(dot(nc, pc) < 0.0f)) return;
  const int u = (int)floor(cam->fx * pc.x / pc.z + cam->cx + 0.5f);
  const int w = (int)floor(cam->fy * pc.y / pc.z + cam->cy + 0.5f);
  const uint z = as_uint(pc.z);
  for (int dy = -splat_px; dy <= splat_px; ++dy) {
    for (int dx = -splat_px; dx <= splat_px; ++dx) {
      const int x = u + dx, y = w + dy;
      if (x < 0 || y < 0 || x >= cam->width || y >= cam->height) continue;
      const int pix = y * cam->width + x;
      if (zbuf[pix] == z && i < zidx[pix]) atomic_min(&zidx[pix], i);
    }
  }
}

// §10.3 step 3, one work-item per pixel of one view. A pixel with valid depth d whose z-buffer
// vertex v has |z_v − d| < assoc_m copies v's skinning (the heat weights); otherwise it is skinned
// by Euclidean distance to the warped nodes ĝ_k (the 4 nearest within radius, Gaussian weights,
// brute force over the nodes). Pixels without depth, or without a node in reach, get ids −1.
__kernel void skin_pixels(__global const float* depth_m, __constant const CameraParams* cam, const float4 wd0,
                          const float4 wd1, const float4 wd2, __global const uint* zbuf, __global const int* zidx,
                          __global const int4* vertex_nodes, __global const float4* vertex_weights,
                          __global const float4* warped_nodes, const int num_nodes, const float assoc_m,
                          const float radius2, const float inv_two_sigma2, __global int4* pixel_nodes,
                          __global float4* pixel_weights) {
  const int x = get_global_id(0), y = get_global_id(1);
  if (x >= cam->width || y >= cam->height) return;
  const int pix = y * cam->width + x;
  const float d = depth_m[pix];
  int4 ids = (int4)(-1, -1, -1, -1);
  float4 w = (float4)(0.0f, 0.0f, 0.0f, 0.0f);
  if (d > 0.0f) {
    const int v = zidx[pix];
    if (v != 0x7FFFFFFF && fabs(as_float(zbuf[pix]) - d) < assoc_m) {
      ids = vertex_nodes[v];
      w = vertex_weights[v];
    } else {
      const float3 p = rows_apply(wd0, wd1, wd2, (float3)((x - cam->cx) * d / cam->fx, (y - cam->cy) * d / cam->fy, d));
      int best[4] = {-1, -1, -1, -1};
      float d2s[4] = {INFINITY, INFINITY, INFINITY, INFINITY};
      for (int k = 0; k < num_nodes; ++k) {
        const float3 e = p - warped_nodes[k].xyz;
        const float d2 = dot(e, e);
        if (!(d2 <= radius2) || !(d2 < d2s[3])) continue;
        int s = 3;
        while (s > 0 && d2 < d2s[s - 1]) {
          d2s[s] = d2s[s - 1];
          best[s] = best[s - 1];
          --s;
        }
        d2s[s] = d2;
        best[s] = k;
      }
      float ws[4] = {0.0f, 0.0f, 0.0f, 0.0f}, total = 0.0f;
      for (int s = 0; s < 4; ++s) {
        if (best[s] < 0) continue;
        ws[s] = exp(-d2s[s] * inv_two_sigma2);
        total += ws[s];
      }
      if (total > 0.0f) {
        ids = (int4)(best[0], best[1], best[2], best[3]);
        w = (float4)(ws[0], ws[1], ws[2], ws[3]) / total;
      }
    }
  }
  pixel_nodes[pix] = ids;
  pixel_weights[pix] = w;
}

// The TSDF gradient of key voxel g by central differences (one-sided where a neighbour is not
// observed), in voxel units; returns 0 when no axis has an observed neighbour pair.
static inline int voxel_gradient(__global const long* keys, __global const int* values,
                                 __global const Voxel* voxels, int hash_mask, int3 g, int slot, float centre,
                                 float3* grad) {
  float gr[3];
  int ok = 1;
  const int lv = local_index(g);
  __global const Voxel* own = voxels + (long)slot * BRICK_VOXELS;
  for (int a = 0; a < 3; ++a) {
    const int3 e = (int3)(a == 0, a == 1, a == 2);
    // Neighbours inside the voxel's own brick (slot) are indexed directly; the others go through the hash.
    const int coord = a == 0 ? (g.x & 7) : (a == 1 ? (g.y & 7) : (g.z & 7));
    const int step = a == 0 ? 1 : (a == 1 ? BRICK_SIZE : BRICK_SIZE * BRICK_SIZE);
    __global const Voxel* p = coord < 7 ? own + lv + step : find_voxel(keys, values, voxels, hash_mask, g + e);
    __global const Voxel* m = coord > 0 ? own + lv - step : find_voxel(keys, values, voxels, hash_mask, g - e);
    const int hp = p != 0 && p->weight > 0.0f;
    const int hm = m != 0 && m->weight > 0.0f;
    if (hp && hm) gr[a] = 0.5f * (p->tsdf - m->tsdf);
    else if (hp) gr[a] = p->tsdf - centre;
    else if (hm) gr[a] = centre - m->tsdf;
    else { gr[a] = 0.0f; ok = 0; }
  }
  *grad = (float3)(gr[0], gr[1], gr[2]);
  return ok && dot(*grad, *grad) > 1e-12f;
}

static inline int3 slot_voxel(__global const int* brick_coords, int slot, int lv) {
  return (int3)(brick_coords[4 * slot] * BRICK_SIZE + (lv & 7), brick_coords[4 * slot + 1] * BRICK_SIZE + ((lv >> 3) & 7),
                brick_coords[4 * slot + 2] * BRICK_SIZE + (lv >> 6));
}

// Once per key, one work-item per voxel of the key pool's slots [0, num_bricks): skins the voxel
// centre x (key space) to the nodes of its brick's candidate list (skin_point). Key voxels do not
// move in key space and the graph is fixed per key, so this is not repeated per frame.
__kernel void skin_key_voxels(__global const int* brick_coords, __constant const VolumeParams* vp,
                              __global const int* cand_offsets, __global const int* cand_nodes,
                              __global const float4* nodes, const float radius2, const float inv_two_sigma2,
                              const int num_bricks, __global int4* skin_nodes, __global float4* skin_weights) {
  const int i = get_global_id(0);
  if (i >= num_bricks * BRICK_VOXELS) return;
  const int slot = i / BRICK_VOXELS;
  const float3 x = (convert_float3(slot_voxel(brick_coords, slot, i % BRICK_VOXELS)) + 0.5f) * vp->voxel_m;
  int4 ids;
  float4 w;
  skin_point(nodes, cand_nodes, cand_offsets[slot], cand_offsets[slot + 1], x, radius2, inv_two_sigma2, &ids, &w);
  skin_nodes[i] = ids;
  skin_weights[i] = w;
}

// Per frame, one work-item per key voxel: warps the skinned voxel centre to
// x̃ = G Σ w_k [R_k(x − g_k) + g_k + t_k] and its TSDF normal likewise (rotation only). Writes
// warped[i] = (x̃, 1), or (0, 0, 0, 0) when unskinned, and warped_normal[i] = (ñ, 1), or 0 when the
// gradient is undefined. Voxels whose largest node residual reaches replace_residual get the flag
// warped[i].w = 2: reset_replaced then clears them (§8, §10.2: replaced by the new data) and the
// volume warp skips them.
__kernel void warp_key_voxels(__global const long* keys, __global const int* values, __global const Voxel* voxels,
                              __global const int* brick_coords, __constant const VolumeParams* vp,
                              __global const float4* nodes, __global const float* node_residual,
                              const float4 g0, const float4 g1, const float4 g2, const float replace_residual,
                              const int num_bricks, __global const int4* skin_nodes,
                              __global const float4* skin_weights, __global float4* warped,
                              __global float4* warped_normal) {
  const int i = get_global_id(0);
  if (i >= num_bricks * BRICK_VOXELS) return;
  const int slot = i / BRICK_VOXELS;
  const int3 g = slot_voxel(brick_coords, slot, i % BRICK_VOXELS);
  const float3 x = (convert_float3(g) + 0.5f) * vp->voxel_m;
  const int4 ids = skin_nodes[i];
  const float4 w = skin_weights[i];
  if (ids.x < 0) {
    warped[i] = (float4)(0.0f, 0.0f, 0.0f, 0.0f);
    warped_normal[i] = (float4)(0.0f, 0.0f, 0.0f, 0.0f);
    return;
  }
  float r = node_residual[ids.x];
  if (ids.y >= 0) r = fmax(r, node_residual[ids.y]);
  if (ids.z >= 0) r = fmax(r, node_residual[ids.z]);
  if (ids.w >= 0) r = fmax(r, node_residual[ids.w]);
  const int replace = r >= replace_residual;
  warped[i] = (float4)(rows_apply(g0, g1, g2, blend_warp(nodes, ids, w, x)), replace ? 2.0f : 1.0f);
  const Voxel vx = voxels[i];
  float3 grad;
  if (vx.weight > 0.0f && voxel_gradient(keys, values, voxels, vp->hash_mask, g, slot, vx.tsdf, &grad)) {
    const float3 n = rows_rotate(g0, g1, g2, blend_rotate(nodes, ids, w, normalize(grad)));
    warped_normal[i] = (float4)(normalize(n), 1.0f);
  } else {
    warped_normal[i] = (float4)(0.0f, 0.0f, 0.0f, 0.0f);
  }
}

// Resets the voxels flagged for replacement by warp_key_voxels (weight 0, colour unset). A separate
// pass so that warp_key_voxels' gradients read consistent neighbours.
__kernel void reset_replaced(__global const float4* warped, const int num_voxels, __global Voxel* voxels) {
  const int i = get_global_id(0);
  if (i >= num_voxels) return;
  if (warped[i].w == 2.0f) {
    voxels[i].weight = 0.0f;
    voxels[i].tsdf = 1.0f;
    voxels[i].color = 0u;
  }
}

// S(I, J) of eq. 10: Σ over shared node ids of min(w_I, w_J).
static inline float same_surface(int4 ia, float4 wa, int4 ib, float4 wb) {
  const int a[4] = {ia.x, ia.y, ia.z, ia.w};
  const float fa[4] = {wa.x, wa.y, wa.z, wa.w};
  const int b[4] = {ib.x, ib.y, ib.z, ib.w};
  const float fb[4] = {wb.x, wb.y, wb.z, wb.w};
  float s = 0.0f;
  for (int p = 0; p < 4; ++p) {
    if (a[p] < 0) continue;
    for (int q = 0; q < 4; ++q) {
      if (b[q] == a[p]) s += fmin(fa[p], fb[q]);
    }
  }
  return s;
}

// §10.2, one work-item per key voxel, once per view (views in order). The warped voxel x̃ projects
// to pixel p (nearest) of depth d; sdf = d − z. Skipped: unskinned voxels, d invalid, sdf < −μ, and
// pixels failing the same-surface test S(voxel, pixel) > same_surface_min (eq. 10, C = 0.8; a pixel
// without skinning fails). Then sdf > μ is free space (tsdf 1, weight free_space_weight), else
// tsdf = sdf/μ with weight (ñ·n_d + 0.5)/1.5 (F4D's incidence weight; 1 when the voxel has no
// normal) times the distance factor (distance_ref/d)² of §10.4; skipped when the weight is ≤ 0. Running weighted average capped at max_weight; colour as in integrate_voxels.
__kernel void fuse_key_view(__global Voxel* voxels, __constant const VolumeParams* vp,
                            __global const float4* warped, __global const float4* warped_normal,
                            __global const int4* skin_nodes, __global const float4* skin_weights,
                            const int num_voxels, __global const float* depth_m, __global const float4* normal_map,
                            __global const uint* color, const int has_color, __global const int4* pixel_nodes,
                            __global const float4* pixel_weights, __constant const CameraParams* cam,
                            const float4 dw0, const float4 dw1, const float4 dw2, const float same_surface_min,
                            const float free_space_weight, const float distance_ref_m) {
  const int i = get_global_id(0);
  if (i >= num_voxels) return;
  const float4 xw = warped[i];
  if (xw.w == 0.0f) return;
  const float3 pc = rows_apply(dw0, dw1, dw2, xw.xyz);
  if (!(pc.z > 0.0f)) return;
  const int u = (int)floor(cam->fx * pc.x / pc.z + cam->cx + 0.5f);
  const int v = (int)floor(cam->fy * pc.y / pc.z + cam->cy + 0.5f);
  if (u < 0 || v < 0 || u >= cam->width || v >= cam->height) return;
  const int pix = v * cam->width + u;
  const float d = depth_m[pix];
  if (!(d > 0.0f)) return;
  const float mu = vp->truncation_m;
  const float sdf = d - pc.z;
  if (sdf < -mu) return;
  if (!(same_surface(skin_nodes[i], skin_weights[i], pixel_nodes[pix], pixel_weights[pix]) > same_surface_min))
    return;
  const int band = sdf <= mu;
  float t = 1.0f, w = free_space_weight;
  if (band) {
    t = sdf / mu;
    const float4 nv = warped_normal[i];
    const float4 nd = normal_map[pix];
    if (nd.w == 0.0f) return;
    w = 1.0f;
    if (nv.w != 0.0f) w = (dot(rows_rotate(dw0, dw1, dw2, nv.xyz), nd.xyz) + 0.5f) / 1.5f;
    const float dr = distance_ref_m / d;
    w *= dr * dr;
  }
  if (!(w > 0.0f)) return;
  const Voxel old = voxels[i];
  const float wsum = old.weight + w;
  Voxel out;
  out.tsdf = (old.tsdf * old.weight + t * w) / wsum;
  out.weight = fmin(wsum, vp->max_weight);
  out.color = old.color;
  if (band && has_color) {
    const uint co = color[pix];
    if ((co >> 24) == 255u) {
      if ((old.color >> 24) == 0u || old.weight == 0.0f) out.color = co | (255u << 24);
      else {
        const float wc = fmin(old.weight, vp->color_max_weight);
        out.color = pack_color((unpack_color(old.color) * wc + unpack_color(co) * w) / (wc + w));
      }
    }
  }
  voxels[i] = out;
}

// The pool slot of brick b in a volume, inserting it when absent (a compare-and-swap on the key,
// the slot from atomic_inc(&counters[0]); a full pool counts the drop in counters[1] and leaves
// the key "known, not allocated"). Returns the slot, or -1.
static inline int insert_brick(__global long* keys, __global int* values, __global int* brick_coords,
                               __global int* counters, int capacity, int hash_mask, int3 b) {
  const long key = brick_key(b);
  uint h = brick_hash(b, hash_mask);
  for (int probe = 0; probe < HASH_MAX_PROBES; ++probe) {
    long k = keys[h];
    if (k == HASH_EMPTY_KEY) {
      const long old = atom_cmpxchg((volatile __global long*)&keys[h], HASH_EMPTY_KEY, key);
      if (old == HASH_EMPTY_KEY) {
        const int slot = atomic_inc(&counters[0]);
        if (slot < capacity) {
          brick_coords[4 * slot + 0] = b.x;
          brick_coords[4 * slot + 1] = b.y;
          brick_coords[4 * slot + 2] = b.z;
          brick_coords[4 * slot + 3] = 0;
          values[h] = slot;
          return slot;
        }
        atomic_inc(&counters[1]);
        return -1;
      }
      k = old;
    }
    if (k == key) return -2;  // present (its slot may still be being published: read it later)
    h = (h + 1) & (uint)hash_mask;
  }
  return -1;
}

// Corner c (bits x, y, z) of the cube at key voxel g: its warped position, or 0 when unusable.
static inline int cube_corner(__global const long* keys, __global const int* values, __global const Voxel* voxels,
                              __global const float4* warped, int hash_mask, int3 g, float3* p, Voxel* vx) {
  const int slot = find_brick(keys, values, hash_mask, brick_of_voxel(g));
  if (slot < 0) return 0;
  const long idx = (long)slot * BRICK_VOXELS + local_index(g);
  const float4 w = warped[idx];
  if (w.w != 1.0f) return 0;  // unskinned, or flagged by the residual (§8: not warped)
  *vx = voxels[idx];
  if (!(vx->weight > 0.0f)) return 0;
  *p = w.xyz;
  return 1;
}

// Data-voxel candidates a cube keeps in mode 1 for mode 2 (a warped cube about one voxel across
// covers one or two lattice points); a cube with more is rasterised again in mode 2.
#define WARP_CANDIDATES 2

// The 6 tetrahedra of the cube split along its 0–7 diagonal (corner bits x = 1, y = 2, z = 4).
// kTetSign: the sign of each one's (e1, e2, e3) determinant in the unwarped cube.
__constant int kTets[6][4] = {{0, 1, 3, 7}, {0, 1, 5, 7}, {0, 2, 3, 7}, {0, 2, 6, 7}, {0, 4, 5, 7}, {0, 4, 6, 7}};
__constant float kTetSign[6] = {1.0f, -1.0f, -1.0f, 1.0f, 1.0f, -1.0f};

// §11, one work-item per key voxel g as the cube (g, g + 1)³ of voxel centres. Used when all 8
// corners are warped, observed, and at least one is inside the band (|tsdf| < 1); dropped when
// "distorted dramatically": a warped edge outside [edge_min, edge_max] voxel sizes, or a
// tetrahedron of the split with non-positive volume (a flip). The warped cube's bounding box is
// scanned over the data lattice (centres (j + 0.5)·voxel); a lattice point inside one of the 6
// warped tetrahedra gets the barycentric interpolation of the corners' tsdf, weight and colour.
//   mode 0: one work-item per 8-voxel x-row of key voxels: insert every data brick each cube's box
//           touches (data pool, counters) and append the row's used cubes to `cubes` with one
//           atomic_add (cube_count[0] counts them);
//   mode 1: one work-item per listed cube: atom_min(votes[j], (bits of |tsdf| << 32) | cube id):
//           the smaller |d| wins, ties the smaller cube id, packed from the key voxel's coordinate
//           (independent of work-item order and of pool-slot order);
//   mode 2: the same cubes: the winner writes its value into the data voxel, weight × weight_scale
//           (the values mode 1 kept per cube, or for a cube that covered more than WARP_CANDIDATES
//           lattice points, rasterised again).
// The cube at key voxel i (pool index): mode 0 returns 1 when the cube is used (its data bricks
// inserted), modes 1 and 2 vote and write; see warp_cubes.
static int warp_cube(__global const long* keys, __global const int* values, __global const Voxel* voxels,
                     __global const int* brick_coords, __constant const VolumeParams* vp, __global const float4* warped,
                     const float edge_min, const float edge_max, const int mode, __global long* dkeys,
                     __global int* dvalues, __global int* dcoords, __global int* dcounters, __global Voxel* dvoxels,
                     __constant const VolumeParams* dvp, __global ulong* votes, const float weight_scale,
                     const int i, __global int4* cand, __global int* cand_n, const int listed) {
  const int slot = i / BRICK_VOXELS;
  const int3 g = slot_voxel(brick_coords, slot, i % BRICK_VOXELS);
  const int hash_mask = vp->hash_mask;
  const int lv = i % BRICK_VOXELS;
  // The tie-break id: the cube's key voxel coordinate, not its pool index (pool slots follow the
  // order the allocating work-items ran in, so a pool-index tie-break would make the data volume
  // differ run to run wherever two cubes give the same |tsdf|, e.g. both truncated at 1). 11 + 11 +
  // 10 bits of x, y, z: unique among the cubes that reach one data voxel unless two of them lie a
  // multiple of 2048 (x, y) or 1024 (z) voxels apart in the key volume (10 m / 5 m at 5 mm).
  const uint cube_id = ((uint)g.x & 0x7FFu) | (((uint)g.y & 0x7FFu) << 11) | (((uint)g.z & 0x3FFu) << 22);
  if (mode == 1) cand_n[listed] = -1;  // until this pass has kept its candidates (the end)
  if (mode == 2) {
    // The candidates mode 1 kept for this cube (data voxel, tsdf, weight, colour): the winners
    // write them. A cube that had more than WARP_CANDIDATES is rasterised again below.
    const int n = cand_n[listed];
    if (n >= 0) {
      for (int c = 0; c < n; ++c) {
        const int4 e = cand[WARP_CANDIDATES * listed + c];
        const float tsdf = as_float(e.y);
        if (votes[e.x] == (((ulong)as_uint(fabs(tsdf)) << 32) | (ulong)cube_id)) {
          Voxel out;
          out.tsdf = tsdf;
          out.weight = as_float(e.z);
          out.color = (uint)e.w;
          dvoxels[e.x] = out;
        }
      }
      return 0;
    }
  }
  // Corners inside the cube's own brick are indexed directly; the others go through the hash.
  const int interior = (lv & 7) < 7 && ((lv >> 3) & 7) < 7 && (lv >> 6) < 7;
  if (warped[i].w != 1.0f || !(voxels[i].weight > 0.0f)) return 0;  // corner 0 unusable
  float3 p[8];
  float t[8], wt[8];
  float3 col[8];
  int colored = 1, band = 0;
  for (int c = 0; c < 8; ++c) {
    Voxel vx;
    if (interior) {
      const int idx = i + (c & 1) + ((c >> 1) & 1) * BRICK_SIZE + (c >> 2) * BRICK_SIZE * BRICK_SIZE;
      const float4 w = warped[idx];
      if (w.w != 1.0f) return 0;
      vx = voxels[idx];
      if (!(vx.weight > 0.0f)) return 0;
      p[c] = w.xyz;
    } else if (!cube_corner(keys, values, voxels, warped, hash_mask, g + (int3)(c & 1, (c >> 1) & 1, c >> 2), &p[c],
                            &vx)) {
      return 0;
    }
    t[c] = vx.tsdf;
    wt[c] = vx.weight;
    col[c] = unpack_color(vx.color);
    if ((vx.color >> 24) == 0u) colored = 0;
    if (fabs(vx.tsdf) < 1.0f) band = 1;
  }
  // Modes 1 and 2 run only on the cubes mode 0 listed, which passed the band, edge and flip tests
  // below on these same corners: they are not repeated.
  if (mode == 0) {
    if (!band) return 0;
    const float voxel_m = vp->voxel_m;
    const float lo2 = edge_min * edge_min * voxel_m * voxel_m, hi2 = edge_max * edge_max * voxel_m * voxel_m;
    for (int c = 0; c < 8; ++c) {
      for (int a = 0; a < 3; ++a) {
        const int n = c | (1 << a);
        if (n == c) continue;
        const float3 e = p[n] - p[c];
        const float l2 = dot(e, e);
        if (l2 < lo2 || l2 > hi2) return 0;
      }
    }
    for (int k = 0; k < 6; ++k) {
      const float3 a = p[kTets[k][0]];
      if (dot(cross(p[kTets[k][1]] - a, p[kTets[k][2]] - a), p[kTets[k][3]] - a) * kTetSign[k] <= 0.0f)
        return 0;
    }
  }
  float3 lo = p[0], hi = p[0];
  for (int c = 1; c < 8; ++c) {
    lo = fmin(lo, p[c]);
    hi = fmax(hi, p[c]);
  }
  const float dvox = dvp->voxel_m;
  const int3 j0 = convert_int3(ceil(lo / dvox - 0.5f));
  const int3 j1 = convert_int3(floor(hi / dvox - 0.5f));
  if (mode == 0) {
    const int3 b0 = brick_of_voxel(j0), b1 = brick_of_voxel(j1);
    for (int bz = b0.z; bz <= b1.z; ++bz)
      for (int by = b0.y; by <= b1.y; ++by)
        for (int bx = b0.x; bx <= b1.x; ++bx)
          insert_brick(dkeys, dvalues, dcoords, dcounters, dvp->capacity, dvp->hash_mask, (int3)(bx, by, bz));
    return 1;
  }
  // Per tetrahedron, what does not depend on the lattice point: e2 × e3 and the determinant.
  float3 n23[6];
  float dets[6];
  for (int k = 0; k < 6; ++k) {
    const float3 a = p[kTets[k][0]];
    n23[k] = cross(p[kTets[k][2]] - a, p[kTets[k][3]] - a);
    dets[k] = dot(p[kTets[k][1]] - a, n23[k]);
  }
  int kept = 0;
  for (int jz = j0.z; jz <= j1.z; ++jz) {
    for (int jy = j0.y; jy <= j1.y; ++jy) {
      for (int jx = j0.x; jx <= j1.x; ++jx) {
        const int3 j = (int3)(jx, jy, jz);
        const float3 q = (convert_float3(j) + 0.5f) * dvox;
        for (int k = 0; k < 6; ++k) {
          const int c0 = kTets[k][0], c1 = kTets[k][1], c2 = kTets[k][2], c3 = kTets[k][3];
          const float3 e1 = p[c1] - p[c0], e2 = p[c2] - p[c0], e3 = p[c3] - p[c0], r = q - p[c0];
          const float det = dets[k];
          if (det == 0.0f) continue;
          const float b1 = dot(r, n23[k]) / det;
          const float b2 = dot(e1, cross(r, e3)) / det;
          const float b3 = dot(e1, cross(e2, r)) / det;
          const float b0 = 1.0f - b1 - b2 - b3;
          const float eps = -1e-5f;
          if (b0 < eps || b1 < eps || b2 < eps || b3 < eps) continue;
          const float tsdf = b0 * t[c0] + b1 * t[c1] + b2 * t[c2] + b3 * t[c3];
          const int dslot = find_brick(dkeys, dvalues, dvp->hash_mask, brick_of_voxel(j));
          if (dslot < 0) break;
          const long didx = (long)dslot * BRICK_VOXELS + local_index(j);
          const ulong vote = ((ulong)as_uint(fabs(tsdf)) << 32) | (ulong)cube_id;
          // Mode 1 votes and keeps the value for mode 2 (its first WARP_CANDIDATES); mode 2, for a
          // cube rasterised again, writes it where the vote was won.
          if (mode == 1 && vote < votes[didx]) atom_min(&votes[didx], vote);  // test first: votes only decrease
          if (mode == 1 ? kept < WARP_CANDIDATES : votes[didx] == vote) {
            Voxel out;
            out.tsdf = tsdf;
            out.weight = fmin((b0 * wt[c0] + b1 * wt[c1] + b2 * wt[c2] + b3 * wt[c3]) * weight_scale, dvp->max_weight);
            out.color = colored ? pack_color(b0 * col[c0] + b1 * col[c1] + b2 * col[c2] + b3 * col[c3]) : 0u;
            if (mode == 1)
              cand[WARP_CANDIDATES * listed + kept] =
                  (int4)((int)didx, as_int(out.tsdf), as_int(out.weight), (int)out.color);
            else
              dvoxels[didx] = out;
          }
          if (mode == 1) ++kept;
          break;
        }
      }
    }
  }
  if (mode == 1) cand_n[listed] = kept <= WARP_CANDIDATES ? kept : -1;
  return 0;
}

__kernel void warp_cubes(__global const long* keys, __global const int* values, __global const Voxel* voxels,
                         __global const int* brick_coords, __constant const VolumeParams* vp,
                         __global const float4* warped, const int num_bricks, const float edge_min,
                         const float edge_max, const int mode, __global long* dkeys, __global int* dvalues,
                         __global int* dcoords, __global int* dcounters, __global Voxel* dvoxels,
                         __constant const VolumeParams* dvp, __global ulong* votes, const float weight_scale,
                         __global int* cubes, __global int* cube_count, __global int4* cand, __global int* cand_n) {
  const int gid = get_global_id(0);
  if (mode == 0) {
    // One work-item per 8-voxel x-row of the key bricks, and one atomic per row for the row's used
    // cubes: a single counter bumped once per cube was half of this kernel's time on PoCL (two
    // cores bouncing its cache line). The order of `cubes` does not matter (modes 1 and 2 are
    // order-independent).
    const int first = gid * 8;
    if (first >= num_bricks * BRICK_VOXELS) return;
    int used[8];
    int n = 0;
    for (int k = 0; k < 8; ++k)
      if (warp_cube(keys, values, voxels, brick_coords, vp, warped, edge_min, edge_max, mode, dkeys, dvalues, dcoords,
                    dcounters, dvoxels, dvp, votes, weight_scale, first + k, cand, cand_n, 0))
        used[n++] = first + k;
    if (n == 0) return;
    const int base = atomic_add(&cube_count[0], n);
    for (int k = 0; k < n; ++k) cubes[base + k] = used[k];
    return;
  }
  if (gid >= cube_count[0]) return;
  warp_cube(keys, values, voxels, brick_coords, vp, warped, edge_min, edge_max, mode, dkeys, dvalues, dcoords, dcounters,
            dvoxels, dvp, votes, weight_scale, cubes[gid], cand, cand_n, gid);
}
