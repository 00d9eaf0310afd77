// Per-view preprocessing (algorithm.md §2.1), launched by fusion/build_views.cc in this order per
// view: bilateral_filter → depth_to_maps (level 0) → pyramid_down → depth_to_maps (levels 1, 2);
// register_color → color_to_intensity → pyramid_down_intensity → intensity_gradient (every level).
// One work-item per output pixel in every kernel; images are #height by #width, row-major.
// Depth is undistorted (pure pinhole) and masked on the host before upload.

// Raw counts → filtered depth in metres (level 0).
//   counts:  ushort counts; a count outside [min_count, max_count] is invalid (the sensor's
//            range_m, converted to counts on the host so the test is exact integer arithmetic)
//   depth_m: float metres, 0 = invalid
// Weight of a valid neighbour q of a valid centre p: exp(-Δd²/σ_d² - r²/σ_s²) (F4D's form, no ½),
// neighbours with |c_q − c_p| > max_delta_counts are skipped. radius 0 is a plain conversion.
__kernel void bilateral_filter(__global const ushort* counts, __constant const CameraParams* cam,
                               const int min_count, const int max_count, const float max_delta_counts,
                               const int radius, const float inv_sigma_range_sq,
                               const float inv_sigma_space_sq, __global float* depth_m) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  const int w = cam->width;
  const int h = cam->height;
  if (x >= w || y >= h) return;
  const int c = counts[y * w + x];
  if (c == 0 || c < min_count || c > max_count) {
    depth_m[y * w + x] = 0.0f;
    return;
  }
  const float unit = cam->unit_m;
  const float dc = (float)c * unit;
  float sum_w = 0.0f;
  float sum_wd = 0.0f;
  for (int dy = -radius; dy <= radius; ++dy) {
    const int yy = y + dy;
    if (yy < 0 || yy >= h) continue;
    for (int dx = -radius; dx <= radius; ++dx) {
      const int xx = x + dx;
      if (xx < 0 || xx >= w) continue;
      const int cq = counts[yy * w + xx];
      if (cq == 0 || cq < min_count || cq > max_count) continue;
      if ((float)abs(cq - c) > max_delta_counts) continue;
      const float dq = (float)cq * unit;
      const float delta = dq - dc;
      const float wq = exp(-delta * delta * inv_sigma_range_sq - (float)(dx * dx + dy * dy) * inv_sigma_space_sq);
      sum_w += wq;
      sum_wd += wq * dq;
    }
  }
  depth_m[y * w + x] = sum_wd / sum_w;  // the centre itself has weight 1, so sum_w ≥ 1
}

// One axis of the normal's tangent: central difference when both neighbours are valid and
// |d_minus − d_plus| < central_max; otherwise one-sided towards the valid neighbour closer in depth
// when |Δ| < one_sided_max (ties: the + side); otherwise none (returns 0).
static inline int tangent_rule(float d_minus, float d_c, float d_plus, float central_max, float one_sided_max) {
  const bool has_minus = d_minus > 0.0f;
  const bool has_plus = d_plus > 0.0f;
  if (has_minus && has_plus && fabs(d_minus - d_plus) < central_max) return 2;  // central
  const float e_plus = has_plus ? fabs(d_plus - d_c) : INFINITY;
  const float e_minus = has_minus ? fabs(d_c - d_minus) : INFINITY;
  if (e_plus <= e_minus) return e_plus < one_sided_max ? 1 : 0;  // forward
  return e_minus < one_sided_max ? -1 : 0;                        // backward
}

// Depth (metres) → vertex and normal maps of one level.
//   vertex: (x, y, z, 1) in the depth camera frame, or 0 where depth is 0
//   normal: (nx, ny, nz, 1) unit, n·p < 0 (facing the camera), or 0 where either tangent is
//           missing (tangent_rule) or degenerate
__kernel void depth_to_maps(__global const float* depth_m, __constant const CameraParams* cam,
                            const float central_max_m, const float one_sided_max_m,
                            __global float4* vertex, __global float4* normal) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  const int w = cam->width;
  const int h = cam->height;
  if (x >= w || y >= h) return;
  const int i = y * w + x;
  const float dc = depth_m[i];
  if (dc <= 0.0f) {
    vertex[i] = HOLOCAP_INVALID_VERTEX;
    normal[i] = HOLOCAP_INVALID_VERTEX;
    return;
  }
  const float3 pc = camera_unproject(cam, (float)x, (float)y, dc);
  vertex[i] = (float4)(pc, 1.0f);

  const float dl = x > 0 ? depth_m[i - 1] : 0.0f;
  const float dr = x + 1 < w ? depth_m[i + 1] : 0.0f;
  const float du = y > 0 ? depth_m[i - w] : 0.0f;
  const float dd = y + 1 < h ? depth_m[i + w] : 0.0f;
  const int rx = tangent_rule(dl, dc, dr, central_max_m, one_sided_max_m);
  const int ry = tangent_rule(du, dc, dd, central_max_m, one_sided_max_m);
  if (rx == 0 || ry == 0) {
    normal[i] = HOLOCAP_INVALID_VERTEX;
    return;
  }
  const float3 pl = camera_unproject(cam, (float)(x - 1), (float)y, dl);
  const float3 pr = camera_unproject(cam, (float)(x + 1), (float)y, dr);
  const float3 pu = camera_unproject(cam, (float)x, (float)(y - 1), du);
  const float3 pd = camera_unproject(cam, (float)x, (float)(y + 1), dd);
  const float3 tx = rx == 2 ? pr - pl : (rx == 1 ? pr - pc : pc - pl);
  const float3 ty = ry == 2 ? pd - pu : (ry == 1 ? pd - pc : pc - pu);
  float3 n = cross(tx, ty);
  const float len = length(n);
  if (!(len > 0.0f)) {
    normal[i] = HOLOCAP_INVALID_VERTEX;
    return;
  }
  n /= len;
  if (dot(n, pc) > 0.0f) n = -n;
  normal[i] = (float4)(n, 1.0f);
}

// Level l (fine) → level l+1 (coarse) depth, 2×2 block average: the reference depth is the
// nearest valid depth of the block (x ∈ {2u, 2u+1}, y ∈ {2v, 2v+1}), and the output is the mean of
// the valid block depths within max_delta_m (3σ_d) of it, so surfaces never blend across edges.
// The coarse pixel's centre is the block's centre, hence cx' = (cx + 0.5)/2 − 0.5.
__kernel void pyramid_down(__global const float* fine_m, __constant const CameraParams* fine_cam,
                           __constant const CameraParams* coarse_cam, const float max_delta_m,
                           __global float* coarse_m) {
  const int u = get_global_id(0);
  const int v = get_global_id(1);
  if (u >= coarse_cam->width || v >= coarse_cam->height) return;
  const int fw = fine_cam->width;
  const int i0 = (2 * v) * fw + 2 * u;
  const float d[4] = {fine_m[i0], fine_m[i0 + 1], fine_m[i0 + fw], fine_m[i0 + fw + 1]};
  float ref = INFINITY;
  for (int k = 0; k < 4; ++k)
    if (d[k] > 0.0f) ref = fmin(ref, d[k]);
  float sum = 0.0f;
  int n = 0;
  for (int k = 0; k < 4; ++k) {
    if (d[k] > 0.0f && d[k] - ref <= max_delta_m) {
      sum += d[k];
      ++n;
    }
  }
  coarse_m[v * coarse_cam->width + u] = n > 0 ? sum / (float)n : 0.0f;
}

// Colour registered to the depth pixels (level 0): p = unproject(u, v, d), q = color_T_depth · p
// (rows r0, r1, r2 of the 3×4 matrix), nearest colour pixel round(project(q)); packed 0xAABBGGRR
// with A = 255, or 0 where the depth is invalid, q.z ≤ 0 or the pixel is outside the colour image.
//   rgb: #color_height by #color_width, 3 bytes per pixel (R, G, B), undistorted on the host
__kernel void register_color(__global const float* depth_m, __constant const CameraParams* cam,
                             __global const uchar* rgb, __constant const CameraParams* color_cam,
                             const float4 r0, const float4 r1, const float4 r2, __global uint* color) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  if (x >= cam->width || y >= cam->height) return;
  const int i = y * cam->width + x;
  const float d = depth_m[i];
  uint out = 0u;
  if (d > 0.0f) {
    const float4 p = (float4)(camera_unproject(cam, (float)x, (float)y, d), 1.0f);
    const float3 q = (float3)(dot(r0, p), dot(r1, p), dot(r2, p));
    if (q.z > 0.0f) {
      const float2 uv = camera_project(color_cam, q);
      const int cu = (int)floor(uv.x + 0.5f);
      const int cv = (int)floor(uv.y + 0.5f);
      if (cu >= 0 && cv >= 0 && cu < color_cam->width && cv < color_cam->height) {
        const int j = 3 * (cv * color_cam->width + cu);
        out = (uint)rgb[j] | ((uint)rgb[j + 1] << 8) | ((uint)rgb[j + 2] << 16) | 0xFF000000u;
      }
    }
  }
  color[i] = out;
}

// Registered colour → luminance 0.299 R + 0.587 G + 0.114 B in [0, 1] (level 0); 0 without colour.
// A pixel counts as "has intensity" when its value is > 0, so an exactly black pixel reads as none.
__kernel void color_to_intensity(__global const uint* color, const int width, const int height,
                                 __global float* intensity) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  if (x >= width || y >= height) return;
  const uint c = color[y * width + x];
  float lum = 0.0f;
  if ((c >> 24) != 0u) {
    const float r = (float)(c & 0xFFu);
    const float g = (float)((c >> 8) & 0xFFu);
    const float b = (float)((c >> 16) & 0xFFu);
    lum = (0.299f * r + 0.587f * g + 0.114f * b) * (1.0f / 255.0f);
  }
  intensity[y * width + x] = lum;
}

// Level l → l+1 intensity: mean of the 2×2 block's pixels that have intensity, written only where
// the coarse depth is valid (0 elsewhere).
__kernel void pyramid_down_intensity(__global const float* fine, __constant const CameraParams* fine_cam,
                                     __global const float* coarse_depth_m,
                                     __constant const CameraParams* coarse_cam, __global float* coarse) {
  const int u = get_global_id(0);
  const int v = get_global_id(1);
  const int cw = coarse_cam->width;
  if (u >= cw || v >= coarse_cam->height) return;
  const int fw = fine_cam->width;
  const int i0 = (2 * v) * fw + 2 * u;
  float out = 0.0f;
  if (coarse_depth_m[v * cw + u] > 0.0f) {
    const float s[4] = {fine[i0], fine[i0 + 1], fine[i0 + fw], fine[i0 + fw + 1]};
    float sum = 0.0f;
    int n = 0;
    for (int k = 0; k < 4; ++k) {
      if (s[k] > 0.0f) {
        sum += s[k];
        ++n;
      }
    }
    if (n > 0) out = sum / (float)n;
  }
  coarse[v * cw + u] = out;
}

// Central-difference gradient of one level's intensity: gradient[2i] = dI/du =
// (I(u+1) − I(u−1))/2, gradient[2i+1] = dI/dv, per pixel; a component is 0 when the pixel or either
// neighbour along that axis has no intensity (or lies outside the image).
__kernel void intensity_gradient(__global const float* intensity, const int width, const int height,
                                 __global float* gradient) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  if (x >= width || y >= height) return;
  const int i = y * width + x;
  float gu = 0.0f;
  float gv = 0.0f;
  if (intensity[i] > 0.0f) {
    if (x > 0 && x + 1 < width) {
      const float l = intensity[i - 1];
      const float r = intensity[i + 1];
      if (l > 0.0f && r > 0.0f) gu = 0.5f * (r - l);
    }
    if (y > 0 && y + 1 < height) {
      const float t = intensity[i - width];
      const float b = intensity[i + width];
      if (t > 0.0f && b > 0.0f) gv = 0.5f * (b - t);
    }
  }
  gradient[2 * i] = gu;
  gradient[2 * i + 1] = gv;
}
