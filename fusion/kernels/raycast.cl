// Raycasting of the sparse TSDF (fusion/raycast.cc) and the model-map pyramid. One work-item per
// output pixel; images are #height by #width, row-major. Host twin: tests/reference/raycast_reference.cc.
#pragma OPENCL FP_CONTRACT OFF

// Exit distance of the ray o + t·d from the axis-aligned box [lo, hi].
static inline float box_exit(float3 o, float3 d, float3 lo, float3 hi) {
  float t = INFINITY;
  if (d.x > 0.0f) t = fmin(t, (hi.x - o.x) / d.x);
  if (d.x < 0.0f) t = fmin(t, (lo.x - o.x) / d.x);
  if (d.y > 0.0f) t = fmin(t, (hi.y - o.y) / d.y);
  if (d.y < 0.0f) t = fmin(t, (lo.y - o.y) / d.y);
  if (d.z > 0.0f) t = fmin(t, (hi.z - o.z) / d.z);
  if (d.z < 0.0f) t = fmin(t, (lo.z - o.z) / d.z);
  return t;
}

// Ray-range image (InfiniTAM's "expected depth" pass, done over every allocated brick): one
// work-item per pool slot projects the brick's 8 corners into the camera and widens the
// [z_near, z_far] range (optical-axis depth, metres, as float bits: positive floats order like
// ints, so int32 atomic_min/max apply) of every RANGE_TILE×RANGE_TILE pixel tile its projected
// bounding box covers. A brick reaching behind z = near_m covers the whole image from near_m. Any
// allocated brick a pixel's ray passes through is inside its tile's range, so raycast may start
// just before z_near and stop just after z_far with the same result, and skip tiles with no brick.
// `range` holds (INT_MAX, 0) per tile before the launch.
#define RANGE_TILE 8
__kernel void brick_ray_ranges(__global const int* brick_coords, __global const int* vol_counters,
                               __constant const VolumeParams* vol, __constant const CameraParams* cam,
                               const float4 cw0, const float4 cw1, const float4 cw2,  // camera_T_world
                               const float near_m, const int tiles_x, const int tiles_y,
                               __global int2* range) {
  const int slot = get_global_id(0);
  if (slot >= min(vol_counters[0], vol->capacity)) return;
  const float brick_m = vol->voxel_m * BRICK_SIZE;
  const float3 lo = (float3)((float)brick_coords[4 * slot + 0], (float)brick_coords[4 * slot + 1],
                             (float)brick_coords[4 * slot + 2]) * brick_m;
  float z_lo = INFINITY, z_hi = 0.0f;
  float u_lo = INFINITY, u_hi = -INFINITY, v_lo = INFINITY, v_hi = -INFINITY;
  int behind = 0;
  for (int i = 0; i < 8; ++i) {
    const float3 p = lo + (float3)((float)(i & 1), (float)((i >> 1) & 1), (float)(i >> 2)) * brick_m;
    const float x = dot(cw0.xyz, p) + cw0.w;
    const float y = dot(cw1.xyz, p) + cw1.w;
    const float z = dot(cw2.xyz, p) + cw2.w;
    z_lo = fmin(z_lo, z);
    z_hi = fmax(z_hi, z);
    if (z < near_m) {
      behind = 1;
      continue;
    }
    const float u = cam->fx * x / z + cam->cx;
    const float v = cam->fy * y / z + cam->cy;
    u_lo = fmin(u_lo, u);
    u_hi = fmax(u_hi, u);
    v_lo = fmin(v_lo, v);
    v_hi = fmax(v_hi, v);
  }
  if (!(z_hi >= near_m)) return;  // wholly in front of the near plane's far side: never sampled
  int tx0 = 0, ty0 = 0, tx1 = tiles_x - 1, ty1 = tiles_y - 1;
  if (behind) {
    z_lo = near_m;
  } else {
    // Pixel centres are integers; widen by one pixel against rounding.
    const float w = (float)cam->width, h = (float)cam->height;
    if (u_hi < -1.0f || v_hi < -1.0f || u_lo > w || v_lo > h) return;
    tx0 = max(0, (int)floor(u_lo - 1.0f) / RANGE_TILE);
    ty0 = max(0, (int)floor(v_lo - 1.0f) / RANGE_TILE);
    tx1 = min(tiles_x - 1, (int)floor(fmin(u_hi + 1.0f, w - 1.0f)) / RANGE_TILE);
    ty1 = min(tiles_y - 1, (int)floor(fmin(v_hi + 1.0f, h - 1.0f)) / RANGE_TILE);
  }
  const int zl = as_int(z_lo), zh = as_int(z_hi);
  for (int ty = ty0; ty <= ty1; ++ty)
    for (int tx = tx0; tx <= tx1; ++tx) {
      __global int* r = (__global int*)&range[ty * tiles_x + tx];
      atomic_min(&r[0], zl);
      atomic_max(&r[1], zh);
    }
}

// Ray march per pixel (see fusion/raycast.h for the contract):
//   pose_r0..r2: rows of world_T_camera (R | t), float.
//   Outputs in the camera frame: vertex (x, y, z, 1) / normal (unit, towards the camera, w = 1),
//   colour 0xAABBGGRR and intensity in (0, 1]; all zero where the ray finds no front surface.
__kernel void raycast(__global const long* keys, __global const int* values, __global const Voxel* voxels,
                      __constant const VolumeParams* vol, __constant const CameraParams* cam,
                      const float4 pose_r0, const float4 pose_r1, const float4 pose_r2,
                      const float min_depth_m, const float max_depth_m, const float max_step_m,
                      const int max_steps, __global const int2* range, const int tiles_x,
                      __global float4* vertex, __global float4* normal, __global uint* color,
                      __global float* intensity) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  if (x >= cam->width || y >= cam->height) return;
  const int pix = y * cam->width + x;
  const float voxel_m = vol->voxel_m;
  const float mu = vol->truncation_m;
  const int mask = vol->hash_mask;
  const float brick_m = voxel_m * BRICK_SIZE;

  const float3 dc = (float3)(((float)x - cam->cx) / cam->fx, ((float)y - cam->cy) / cam->fy, 1.0f);
  const float3 dn = dc / sqrt(dc.x * dc.x + dc.y * dc.y + dc.z * dc.z);
  const float3 o = (float3)(pose_r0.w, pose_r1.w, pose_r2.w);
  const float3 d = (float3)(pose_r0.x * dn.x + pose_r0.y * dn.y + pose_r0.z * dn.z,
                            pose_r1.x * dn.x + pose_r1.y * dn.y + pose_r1.z * dn.z,
                            pose_r2.x * dn.x + pose_r2.y * dn.y + pose_r2.z * dn.z);
  // The tile's range (brick_ray_ranges): no allocated brick projects here → no surface; otherwise
  // march only [z_near − voxel, z_far + voxel], which holds every allocated brick on this ray.
  const int2 zr = range[(y / RANGE_TILE) * tiles_x + x / RANGE_TILE];
  const float z_near = zr.x == INT_MAX ? INFINITY : fmax(min_depth_m, as_float(zr.x) - voxel_m);
  const float z_far = zr.x == INT_MAX ? 0.0f : fmin(max_depth_m, as_float(zr.y) + voxel_m);
  float t = z_near / dn.z;
  const float t_end = z_far / dn.z;
  const float skip_eps = voxel_m * 1e-3f;

  float prev_sdf = 0.0f, prev_t = 0.0f;
  int have_prev = 0;
  int hit = 0;
  float t_hit = 0.0f;
  int3 last_b = (int3)(0, 0, 0);
  int last_slot = -2;  // -2: nothing looked up yet
  for (int step = 0; step < max_steps && t < t_end; ++step) {
    const float3 p = o + t * d;
    const int3 b = brick_of_point(p, voxel_m);
    // Consecutive steps mostly stay in one brick: look it up only when the brick changes.
    if (b.x != last_b.x || b.y != last_b.y || b.z != last_b.z || last_slot == -2) {
      last_slot = find_brick(keys, values, mask, b);
      last_b = b;
    }
    if (last_slot < 0) {
      // Empty-space skip: jump to where the ray leaves this unallocated brick.
      const float3 lo = convert_float3(b) * brick_m;
      const float t_exit = box_exit(o, d, lo, lo + brick_m);
      t = fmax(t_exit, t) + skip_eps;
      have_prev = 0;
      continue;
    }
    float sdf;
    if (!trilinear_tsdf(keys, values, voxels, mask, voxel_m, p, &sdf)) {
      have_prev = 0;
      t += voxel_m;
      continue;
    }
    if (have_prev && prev_sdf > 0.0f && sdf < 0.0f) {
      // Zero crossing +→−: linear interpolation, then one regula-falsi refinement.
      float ta = prev_t, sa = prev_sdf, tb = t, sb = sdf;
      t_hit = ta + (tb - ta) * sa / (sa - sb);
      float sm;
      if (trilinear_tsdf(keys, values, voxels, mask, voxel_m, o + t_hit * d, &sm)) {
        if (sm > 0.0f) {
          ta = t_hit;
          sa = sm;
        } else {
          tb = t_hit;
          sb = sm;
        }
        if (sa > 0.0f && sb < 0.0f) t_hit = ta + (tb - ta) * sa / (sa - sb);
      }
      hit = 1;
      break;
    }
    if (have_prev && prev_sdf < 0.0f && sdf > 0.0f) break;  // a back face: no front surface here
    prev_sdf = sdf;
    prev_t = t;
    have_prev = 1;
    // Inside the band the TSDF bounds the distance to the surface: step 0.8·sdf·μ, at least one
    // voxel, at most max_step_m (0.8 μ by default).
    t += clamp(0.8f * sdf * mu, voxel_m, max_step_m);
  }

  float4 v_out = (float4)(0.0f, 0.0f, 0.0f, 0.0f);
  float4 n_out = v_out;
  uint c_out = 0u;
  float i_out = 0.0f;
  if (hit) {
    const float3 p = o + t_hit * d;
    float sx0, sx1, sy0, sy1, sz0, sz1;
    const float h = voxel_m;
    int ok = trilinear_tsdf(keys, values, voxels, mask, voxel_m, p - (float3)(h, 0.0f, 0.0f), &sx0);
    ok = ok && trilinear_tsdf(keys, values, voxels, mask, voxel_m, p + (float3)(h, 0.0f, 0.0f), &sx1);
    ok = ok && trilinear_tsdf(keys, values, voxels, mask, voxel_m, p - (float3)(0.0f, h, 0.0f), &sy0);
    ok = ok && trilinear_tsdf(keys, values, voxels, mask, voxel_m, p + (float3)(0.0f, h, 0.0f), &sy1);
    ok = ok && trilinear_tsdf(keys, values, voxels, mask, voxel_m, p - (float3)(0.0f, 0.0f, h), &sz0);
    ok = ok && trilinear_tsdf(keys, values, voxels, mask, voxel_m, p + (float3)(0.0f, 0.0f, h), &sz1);
    const float3 g = (float3)(sx1 - sx0, sy1 - sy0, sz1 - sz0);
    const float gl = sqrt(g.x * g.x + g.y * g.y + g.z * g.z);
    if (ok && gl > 0.0f) {
      const float3 gw = g / gl;
      // Camera frame: Rᵀ·g (columns of R are the rows' components).
      const float3 nc = (float3)(pose_r0.x * gw.x + pose_r1.x * gw.y + pose_r2.x * gw.z,
                                 pose_r0.y * gw.x + pose_r1.y * gw.y + pose_r2.y * gw.z,
                                 pose_r0.z * gw.x + pose_r1.z * gw.y + pose_r2.z * gw.z);
      const float3 vc = t_hit * dn;
      v_out = (float4)(vc, 1.0f);
      n_out = (float4)(nc, 1.0f);
      float s;
      float3 rgb;
      int has_color = 0;
      if (trilinear_tsdf_color(keys, values, voxels, mask, voxel_m, p, &s, &rgb, &has_color) && has_color) {
        c_out = pack_color(rgb);
        i_out = fmax((0.299f * rgb.x + 0.587f * rgb.y + 0.114f * rgb.z) * (1.0f / 255.0f), 1e-6f);
      }
    }
  }
  vertex[pix] = v_out;
  normal[pix] = n_out;
  color[pix] = c_out;
  intensity[pix] = i_out;
}

// Model maps level l → l+1 (intrinsics halved as in BuildViews): a coarse pixel averages the valid
// pixels of its 2×2 block whose depth lies within max_delta_m of the block's nearest depth; the
// normal is the renormalised sum, intensity and colour the mean over those with intensity.
__kernel void downsample_raycast_maps(__global const float4* fine_vertex, __global const float4* fine_normal,
                                      __global const uint* fine_color, __global const float* fine_intensity,
                                      const int fine_width, const int fine_height, const int width,
                                      const int height, const float max_delta_m, __global float4* vertex,
                                      __global float4* normal, __global uint* color, __global float* intensity) {
  const int u = get_global_id(0);
  const int v = get_global_id(1);
  if (u >= width || v >= height) return;
  float z_min = INFINITY;
  for (int k = 0; k < 4; ++k) {
    const int fx = 2 * u + (k & 1), fy = 2 * v + (k >> 1);
    if (fx >= fine_width || fy >= fine_height) continue;
    const float4 p = fine_vertex[fy * fine_width + fx];
    if (p.w > 0.0f) z_min = fmin(z_min, p.z);
  }
  float3 vs = (float3)(0.0f), ns = (float3)(0.0f), cs = (float3)(0.0f);
  float is = 0.0f;
  int n = 0, nc = 0;
  for (int k = 0; k < 4; ++k) {
    const int fx = 2 * u + (k & 1), fy = 2 * v + (k >> 1);
    if (fx >= fine_width || fy >= fine_height) continue;
    const int i = fy * fine_width + fx;
    const float4 p = fine_vertex[i];
    if (!(p.w > 0.0f) || p.z - z_min > max_delta_m) continue;
    vs += p.xyz;
    ns += fine_normal[i].xyz;
    ++n;
    if (fine_intensity[i] > 0.0f) {
      is += fine_intensity[i];
      cs += unpack_color(fine_color[i]);
      ++nc;
    }
  }
  const int o = v * width + u;
  const float nl = sqrt(ns.x * ns.x + ns.y * ns.y + ns.z * ns.z);
  if (n == 0 || !(nl > 0.0f)) {
    vertex[o] = (float4)(0.0f);
    normal[o] = (float4)(0.0f);
    color[o] = 0u;
    intensity[o] = 0.0f;
    return;
  }
  vertex[o] = (float4)(vs / (float)n, 1.0f);
  normal[o] = (float4)(ns / nl, 1.0f);
  color[o] = nc ? pack_color(cs / (float)nc) : 0u;
  intensity[o] = nc ? is / (float)nc : 0.0f;
}
