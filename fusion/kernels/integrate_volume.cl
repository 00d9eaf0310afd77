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

// Step A, one work-item per pixel of one view. A valid depth d (metres) spans the band
// z ∈ [max(d − μ, 1 mm), d + μ] along the pixel's ray; every brick that segment passes through is
// touched, found by a 3-D DDA in brick units (Amanatides & Woo 1987).
__kernel void allocate_bricks(__global const float* depth_m, __constant const CameraParams* cam,
                              const float4 wd0, const float4 wd1, const float4 wd2,  // world_T_depth
                              __constant const VolumeParams* vp, __global long* keys, __global int* values,
                              __global int* brick_coords, __global int* vol_counters, __global int* stamps,
                              __global int* visible, __global int* frame_counters, const int frame) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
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

// Step B, one work-item per 8-voxel z-column of the compacted visible bricks (64 per brick, one
// brick per work-group; adjacent work-items touch adjacent voxels, so accesses coalesce on a GPU),
// for one view (views are fused in order, one launch each). The column's camera-frame points are
// one transform plus k steps along the rotated z axis. Per observation (algorithm.md §10.4, rigid
// form):
//   voxel centre → depth camera, nearest pixel (u, v) = round(project), (d, w_band) = obs there;
//   sdf = d − z (projective, along the optical axis); skip when d is invalid or sdf < −μ;
//   sdf > μ (free space):  tsdf = 1, w = free_space_weight;
//   otherwise:             tsdf = sdf/μ, w = w_band (skip when the pixel's normal is invalid);
//   skip when w ≤ 0; tsdf ← (tsdf·W + t·w)/(W + w); W ← min(W + w, max_weight).
//   Colour (band only, when the view has colour and the pixel's alpha is 255): the first colour is
//   taken as is, later ones blend as (c·W + c_obs·w)/(W + w) with the pre-update W, stored as 8 bits.
__kernel void integrate_voxels(__global const int* visible_slots, __global const int* brick_coords,
                               __global Voxel* voxels, __constant const VolumeParams* vp,
                               __global const float2* obs, __global const uint* color, const int has_color,
                               __constant const CameraParams* cam,
                               const float4 dw0, const float4 dw1, const float4 dw2,  // depth_T_world
                               const float free_space_weight, const int num_columns) {
  const int gid = get_global_id(0);
  if (gid >= num_columns) return;
  const int slot = visible_slots[gid >> 6];
  const int col = gid & 63;
  const int cx = col & 7, cy = col >> 3;
  const int3 g = (int3)(brick_coords[4 * slot + 0] * BRICK_SIZE + cx, brick_coords[4 * slot + 1] * BRICK_SIZE + cy,
                        brick_coords[4 * slot + 2] * BRICK_SIZE);
  const float voxel_m = vp->voxel_m;
  const float mu = vp->truncation_m;
  const float max_weight = vp->max_weight;
  const float fx = cam->fx, fy = cam->fy, ccx = cam->cx, ccy = cam->cy;
  const int width = cam->width, height = cam->height;
  const float3 pc0 = apply_rows(dw0, dw1, dw2, (convert_float3(g) + 0.5f) * voxel_m);
  const float3 dz = (float3)(dw0.z, dw1.z, dw2.z) * voxel_m;
  __global Voxel* column = voxels + (long)slot * BRICK_VOXELS + cy * BRICK_SIZE + cx;
  for (int k = 0; k < BRICK_SIZE; ++k) {
    const float3 pc = pc0 + (float)k * dz;
    if (!(pc.z > 0.0f)) continue;
    const float inv_z = 1.0f / pc.z;
    const int ui = (int)floor(fx * pc.x * inv_z + ccx + 0.5f);
    const int vi = (int)floor(fy * pc.y * inv_z + ccy + 0.5f);
    if (ui < 0 || vi < 0 || ui >= width || vi >= height) continue;
    const int pix = vi * width + ui;
    const float2 o = obs[pix];
    const float d = o.x;
    if (!(d > 0.0f)) continue;
    const float sdf = d - pc.z;
    if (sdf < -mu) continue;
    const bool band = sdf <= mu;
    const float t = band ? sdf / mu : 1.0f;
    const float w = band ? o.y : free_space_weight;
    if (!(w > 0.0f)) continue;
    __global Voxel* vox = column + k * (BRICK_SIZE * BRICK_SIZE);
    const Voxel old = *vox;
    const float wsum = old.weight + w;
    Voxel out;
    out.tsdf = (old.tsdf * old.weight + t * w) / wsum;
    out.weight = fmin(wsum, max_weight);
    out.color = old.color;
    if (band && has_color) {
      const uint co = color[pix];
      if ((co >> 24) == 255u) {
        if ((old.color >> 24) == 0u || old.weight == 0.0f) {
          out.color = co | (255u << 24);
        } else {
          out.color = pack_color((unpack_color(old.color) * old.weight + unpack_color(co) * w) / wsum);
        }
      }
    }
    *vox = out;
  }
}
