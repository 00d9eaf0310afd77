// Rigid (static) projective TSDF integration into the sparse two-level volume (algorithm.md §10.2,
// §10.4, §12), launched by fusion/integrate_volume.cc in this order per frame:
//   allocate_bricks (once per view) → compact_visible (one work-group) → [host reads 8 counters]
//   → observation_weights + integrate_voxels (once per view, over the compacted visible bricks).
// Layout and hash helpers: tsdf_common.clh. Camera frame: x right, y down, z forward, metres.

// Row-major rigid transform as three rows (r.w holds the translation).
static inline float3 apply_rows(float4 r0, float4 r1, float4 r2, float3 p) {
  return (float3)(dot(r0.xyz, p) + r0.w, dot(r1.xyz, p) + r1.w, dot(r2.xyz, p) + r2.w);
}

// Finds or inserts brick b in the hash table; returns the hash index, or -1 when no slot is free
// within HASH_MAX_PROBES. The work-item whose compare-and-swap publishes the key takes a pool slot
// with atomic_inc(&counters[0]); when the pool is full the key stays with value -1 ("known, not
// allocated": find_brick reports it as missing) and counters[1] counts the drop once per brick.
// The first work-item to touch the entry in this frame (stamp != frame) appends it to `visible`.
static inline int touch_brick(__global long* keys, __global int* values, __global int* brick_coords,
                              __global int* vol_counters, __global int* stamps, __global int* visible,
                              __global int* frame_counters, int capacity, int hash_mask, int frame, int3 b) {
  const long key = brick_key(b);
  uint h = brick_hash(b, hash_mask);
  int found = -1;
  for (int probe = 0; probe < HASH_MAX_PROBES; ++probe) {
    const long k = keys[h];
    if (k == key) {
      found = (int)h;
      break;
    }
    if (k == HASH_EMPTY_KEY) {
      const long old = atom_cmpxchg((volatile __global long*)&keys[h], HASH_EMPTY_KEY, key);
      if (old == HASH_EMPTY_KEY) {
        const int slot = atomic_inc(&vol_counters[0]);
        if (slot < capacity) {
          brick_coords[4 * slot + 0] = b.x;
          brick_coords[4 * slot + 1] = b.y;
          brick_coords[4 * slot + 2] = b.z;
          brick_coords[4 * slot + 3] = 0;
          values[h] = slot;
          atomic_inc(&frame_counters[2]);  // newly allocated this frame
        } else {
          atomic_inc(&vol_counters[1]);  // dropped since Reset()
        }
        found = (int)h;
        break;
      }
      if (old == key) {
        found = (int)h;
        break;
      }
    }
    h = (h + 1) & (uint)hash_mask;
  }
  if (found < 0) {
    atomic_inc(&frame_counters[3]);  // probe limit reached (per attempt, not per brick)
    return -1;
  }
  if (stamps[found] != frame && atomic_xchg(&stamps[found], frame) != frame) {
    visible[atomic_inc(&frame_counters[0])] = found;
  }
  return found;
}

// Step A, one work-item per sampled pixel of one view: pixel (stride·i, stride·j) for work-item
// (i, j), every pixel at stride 1. A valid depth d (metres) spans the band z ∈ [max(d − μ, 1 mm),
// d + μ] along the pixel's ray; every brick that segment passes through is touched, found by a 3-D
// DDA in brick units (Amanatides & Woo 1987).
__kernel void allocate_bricks(__global const float* depth_m, __constant const CameraParams* cam,
                              const float4 wd0, const float4 wd1, const float4 wd2,  // world_T_depth
                              __constant const VolumeParams* vp, __global long* keys, __global int* values,
                              __global int* brick_coords, __global int* vol_counters, __global int* stamps,
                              __global int* visible, __global int* frame_counters, const int frame,
                              const int stride) {
  const int x = get_global_id(0) * stride;
  const int y = get_global_id(1) * stride;
  if (x >= cam->width || y >= cam->height) return;
  const float d = depth_m[y * cam->width + x];
  if (!(d > 0.0f)) return;
  const float mu = vp->truncation_m;
  const float inv_brick = 1.0f / (vp->voxel_m * BRICK_SIZE);
  const float3 ray = (float3)(((float)x - cam->cx) / cam->fx, ((float)y - cam->cy) / cam->fy, 1.0f);
  const float z0 = fmax(d - mu, 0.001f);
  const float z1 = d + mu;
  const float3 q0 = apply_rows(wd0, wd1, wd2, ray * z0) * inv_brick;
  const float3 q1 = apply_rows(wd0, wd1, wd2, ray * z1) * inv_brick;
  // Brick coordinates must fit the key (|b| < 2^20, i.e. ±42 km at 5 mm voxels).
  const float lim = (float)(BRICK_COORD_BIAS - 2);
  if (any(fabs(q0) > lim) || any(fabs(q1) > lim)) return;
  int3 b = convert_int3(floor(q0));
  const int3 bend = convert_int3(floor(q1));
  const float3 dq = q1 - q0;
  const int3 step = (int3)(dq.x > 0 ? 1 : -1, dq.y > 0 ? 1 : -1, dq.z > 0 ? 1 : -1);
  const float inf = INFINITY;
  const float3 adq = fabs(dq);
  float3 tdelta = (float3)(adq.x > 0 ? 1.0f / adq.x : inf, adq.y > 0 ? 1.0f / adq.y : inf,
                           adq.z > 0 ? 1.0f / adq.z : inf);
  float3 tmax;
  tmax.x = adq.x > 0 ? (step.x > 0 ? ((float)b.x + 1.0f - q0.x) : (q0.x - (float)b.x)) * tdelta.x : inf;
  tmax.y = adq.y > 0 ? (step.y > 0 ? ((float)b.y + 1.0f - q0.y) : (q0.y - (float)b.y)) * tdelta.y : inf;
  tmax.z = adq.z > 0 ? (step.z > 0 ? ((float)b.z + 1.0f - q0.z) : (q0.z - (float)b.z)) * tdelta.z : inf;
  const int max_steps = abs(bend.x - b.x) + abs(bend.y - b.y) + abs(bend.z - b.z);
  const int capacity = vp->capacity;
  const int mask = vp->hash_mask;
  for (int i = 0; i <= max_steps; ++i) {
    touch_brick(keys, values, brick_coords, vol_counters, stamps, visible, frame_counters, capacity, mask, frame, b);
    if (b.x == bend.x && b.y == bend.y && b.z == bend.z) break;
    if (tmax.x <= tmax.y && tmax.x <= tmax.z) {
      if (tmax.x > 1.0f) break;
      b.x += step.x;
      tmax.x += tdelta.x;
    } else if (tmax.y <= tmax.z) {
      if (tmax.y > 1.0f) break;
      b.y += step.y;
      tmax.y += tdelta.y;
    } else {
      if (tmax.z > 1.0f) break;
      b.z += step.z;
      tmax.z += tdelta.z;
    }
  }
}

// One work-group. Turns the visible hash entries into pool slots (dropping entries the pool had no
// room for, counted in frame_counters[1]) and snapshots the counters the host reads once:
//   frame_counters: [0] visible entries, [1] visible but dropped, [2] newly allocated,
//                   [3] probe-limit failures, [4] live visible slots (compacted), [5] bricks in use,
//                   [6] dropped since Reset().
__kernel void compact_visible(__global const int* visible, __global const int* values,
                              __global const int* vol_counters, __constant const VolumeParams* vp,
                              __global int* visible_slots, __global int* frame_counters) {
  const int n = frame_counters[0];
  for (int i = get_local_id(0); i < n; i += get_local_size(0)) {
    const int slot = values[visible[i]];
    if (slot >= 0) {
      visible_slots[atomic_inc(&frame_counters[4])] = slot;
    } else {
      atomic_inc(&frame_counters[1]);
    }
  }
  barrier(CLK_GLOBAL_MEM_FENCE);
  if (get_local_id(0) == 0) {
    frame_counters[5] = min(vol_counters[0], vp->capacity);
    frame_counters[6] = vol_counters[1];
  }
}

// Step B0, one work-item per pixel of one view: the observation a voxel projecting to this pixel
// receives, obs = (d, w_band) with d the depth (0 = invalid) and w_band the band weight
//   w_band = (max(0, −n·r̂)/incidence_ref)² · (distance_ref/d)²,
// r̂ the pixel's unit ray and n its normal (w_band = 0 where the normal is invalid). It depends on the
// pixel alone, so it is computed once per pixel instead of once per voxel.
__kernel void observation_weights(__global const float* depth_m, __global const float4* normal,
                                  __constant const CameraParams* cam, const float inv_incidence_ref,
                                  const float distance_ref_m, __global float2* obs) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  if (x >= cam->width || y >= cam->height) return;
  const int pix = y * cam->width + x;
  const float d = depth_m[pix];
  float w = 0.0f;
  const float4 n = normal[pix];
  if (d > 0.0f && n.w != 0.0f) {
    const float3 r = normalize((float3)(((float)x - cam->cx) / cam->fx, ((float)y - cam->cy) / cam->fy, 1.0f));
    const float c = fmax(0.0f, -dot(n.xyz, r)) * inv_incidence_ref;
    const float dr = distance_ref_m / d;
    w = c * c * dr * dr;
  }
  obs[pix] = (float2)(d > 0.0f ? d : 0.0f, w);
}

// True when no lane of a comparison mask (0 or −1 per lane) is set: the lanes narrowed to bytes and
// tested as one 64-bit word, where any() tests the lanes' sign bits one by one on PoCL.
static inline bool none8(int8 m) { return as_ulong(convert_char8(m)) == 0ul; }

// Step B, one work-item per 8-voxel x-row of the compacted visible bricks (64 rows per brick, one
// brick per work-group, for one view: views are fused in order, one launch each). The row's 8
// voxels are the 8 lanes of float8 / int8 arithmetic: their camera-frame points are one transform
// plus k steps along the rotated x axis, and projection, rounding and the TSDF update run in the
// lanes without branches (PoCL runs a work-item's code scalar and does not vectorise the voxel loop
// by itself; the lanes make it 8-wide on a CPU). Only the observation gathers and the stores are per
// lane; the row's voxels are 96 contiguous bytes, and adjacent work-items take adjacent rows, so
// accesses stay local on a CPU and coalesce on a GPU. Per observation (algorithm.md §10.4, rigid
// form):
//   voxel centre → depth camera, nearest pixel (u, v) = round(project), (d, w_band) = obs there;
//   sdf = d − z (projective, along the optical axis); skip when d is invalid or sdf < −μ;
//   sdf > μ (free space):  tsdf = 1, w = free_space_weight;
//   otherwise:             tsdf = sdf/μ, w = w_band (skip when the pixel's normal is invalid);
//   skip when w ≤ 0; tsdf ← (tsdf·W + t·w)/(W + w); W ← min(W + w, max_weight).
//   Colour (band only, when the view has colour and the pixel's alpha is 255): the first colour is
//   taken as is, later ones blend as (c·W_c + c_obs·w)/(W_c + w) with W_c = min(W, color_max_weight)
//   of the pre-update W, stored as 8 bits.
__kernel void integrate_voxels(__global const int* restrict visible_slots, __global const int* restrict brick_coords,
                               __global Voxel* restrict voxels, __constant const VolumeParams* restrict vp,
                               __global const float2* restrict obs, __global const uint* restrict color,
                               const int has_color, __constant const CameraParams* restrict cam,
                               const float4 dw0, const float4 dw1, const float4 dw2,  // depth_T_world
                               const float free_space_weight, const int num_rows) {
  const int gid = get_global_id(0);
  if (gid >= num_rows) return;
  const int slot = visible_slots[gid >> 6];
  const int row = gid & 63;
  const int ry = row & 7, rz = row >> 3;
  const int3 g = (int3)(brick_coords[4 * slot + 0] * BRICK_SIZE, brick_coords[4 * slot + 1] * BRICK_SIZE + ry,
                        brick_coords[4 * slot + 2] * BRICK_SIZE + rz);
  const float voxel_m = vp->voxel_m;
  const float mu = vp->truncation_m;
  const float max_weight = vp->max_weight;
  const float fx = cam->fx, fy = cam->fy, ccx = cam->cx, ccy = cam->cy;
  const int width = cam->width, height = cam->height;
  const float3 pc0 = apply_rows(dw0, dw1, dw2, (convert_float3(g) + 0.5f) * voxel_m);
  const float3 dx = (float3)(dw0.x, dw1.x, dw2.x) * voxel_m;
  const float8 lane = (float8)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f);
  const float8 px = pc0.x + lane * dx.x;
  const float8 py = pc0.y + lane * dx.y;
  const float8 pz = pc0.z + lane * dx.z;
  const int8 front = isgreater(pz, (float8)(0.0f));
  const float8 inv_z = 1.0f / select((float8)(1.0f), pz, front);
  // Nearest pixel = floor(u + ½). The bounds are tested on the float (floor(a) ∈ [0, w) ⟺ a ∈ [0, w)
  // for an integer w; NaN fails both), so truncation, which equals floor for a ≥ 0, rounds: no
  // floor or saturation code per lane. Lanes outside the image are selected away below.
  const float8 uf = fx * px * inv_z + (ccx + 0.5f);
  const float8 vf = fy * py * inv_z + (ccy + 0.5f);
  const int8 inside = front & isgreaterequal(uf, (float8)(0.0f)) & isless(uf, (float8)((float)width)) &
                      isgreaterequal(vf, (float8)(0.0f)) & isless(vf, (float8)((float)height));
  if (none8(inside)) return;
  const int8 ui = convert_int8(select((float8)(0.0f), uf, inside));
  const int8 vi = convert_int8(select((float8)(0.0f), vf, inside));
  // Lane-wise gathers written out per component, so the lanes are assembled in registers.
  const int8 pix = select((int8)(0), vi * width + ui, inside);
  const float2 o0 = obs[pix.s0], o1 = obs[pix.s1], o2 = obs[pix.s2], o3 = obs[pix.s3];
  const float2 o4 = obs[pix.s4], o5 = obs[pix.s5], o6 = obs[pix.s6], o7 = obs[pix.s7];
  const float8 d = (float8)(o0.x, o1.x, o2.x, o3.x, o4.x, o5.x, o6.x, o7.x);
  const float8 sdf = d - pz;
  const int8 band = islessequal(sdf, (float8)(mu));
  const float8 t = select((float8)(1.0f), sdf * (1.0f / mu), band);
  const float8 w = select((float8)(free_space_weight), (float8)(o0.y, o1.y, o2.y, o3.y, o4.y, o5.y, o6.y, o7.y), band);
  const int8 active = inside & isgreater(d, (float8)(0.0f)) & isgreaterequal(sdf, (float8)(-mu)) &
                      isgreater(w, (float8)(0.0f));
  if (none8(active)) return;
  // The row's 8 voxels (tsdf, weight, colour interleaved) as 24 words, moved as integers so the
  // colour words pass unchanged; each voxel belongs to this work-item alone, so the row is written
  // back whole, inactive lanes unchanged. Word 3k is voxel k's tsdf, 3k + 1 its weight, 3k + 2 its
  // colour.
  __global uint* rowp =
      (__global uint*)(voxels + (long)slot * BRICK_VOXELS + rz * (BRICK_SIZE * BRICK_SIZE) + ry * BRICK_SIZE);
  const uint8 a = vload8(0, rowp), b = vload8(1, rowp), c = vload8(2, rowp);
  const float8 T = as_float8((uint8)(a.s0, a.s3, a.s6, b.s1, b.s4, b.s7, c.s2, c.s5));
  const float8 W = as_float8((uint8)(a.s1, a.s4, a.s7, b.s2, b.s5, c.s0, c.s3, c.s6));
  const float8 wsum = W + w;
  const uint8 nt = as_uint8(select(T, (T * W + t * w) / wsum, active));
  const uint8 nw = as_uint8(select(W, fmin(wsum, max_weight), active));
  vstore8((uint8)(nt.s0, nw.s0, a.s2, nt.s1, nw.s1, a.s5, nt.s2, nw.s2), 0, rowp);
  vstore8((uint8)(b.s0, nt.s3, nw.s3, b.s3, nt.s4, nw.s4, b.s6, nt.s5), 1, rowp);
  vstore8((uint8)(nw.s5, c.s1, nt.s6, nw.s6, c.s4, nt.s7, nw.s7, c.s7), 2, rowp);
  const int8 colour = active & band;
  if (!has_color || none8(colour)) return;
  int use[8], pixl[8];
  float old_w[8], obs_w[8], wsum_l[8];
  vstore8(colour, 0, use);
  vstore8(pix, 0, pixl);
  vstore8(W, 0, old_w);
  vstore8(w, 0, obs_w);
  vstore8(wsum, 0, wsum_l);
  __global uint* colour_word = rowp + 2;
  for (int l = 0; l < 8; ++l) {
    if (!use[l]) continue;
    const uint co = color[pixl[l]];
    if ((co >> 24) != 255u) continue;
    const uint oc = colour_word[3 * l];
    const float wc = fmin(old_w[l], vp->color_max_weight);
    colour_word[3 * l] = ((oc >> 24) == 0u || old_w[l] == 0.0f)
                             ? (co | (255u << 24))
                             : pack_color((unpack_color(oc) * wc + unpack_color(co) * obs_w[l]) / (wc + obs_w[l]));
  }
}
