// The per-triangle atlas of algorithm.md §14: per-vertex view weights, then one work-item per
// pair square that blends, per texel, every colour camera which sees it. Host twin: atlas/atlas_baker.cc;
// layout: atlas/atlas_layout.h; reference: tests/reference/atlas_reference.cc.

#define ATLAS_INSET 0.125f

// Corner c of triangle t in texel units (AtlasLayout::CornerTexel).
static inline float2 atlas_corner(const int t, const int c, const int square, const int per_row) {
  const int p = t / 2;
  const float ox = (float)((p % per_row) * square), oy = (float)((p / per_row) * square);
  const float s = (float)square, e = ATLAS_INSET;
  float2 q;
  if ((t & 1) == 0) {
    q = c == 0 ? (float2)(1.5f + 2.0f * e, 0.5f + e)
               : (c == 1 ? (float2)(s - 0.5f - e, 0.5f + e) : (float2)(s - 0.5f - e, s - 1.5f - 2.0f * e));
  } else {
    q = c == 0 ? (float2)(0.5f + e, 2.5f + 2.0f * e)
               : (c == 1 ? (float2)(0.5f + e, s - 0.5f - e) : (float2)(s - 2.5f - 2.0f * e, s - 0.5f - e));
  }
  return q + (float2)(ox, oy);
}

// Per vertex and view: w = disc · w_n² with w_n = max(0, n̂·v̂)^k (0 when n̂·v̂ < min_dot), v̂ towards
// the colour camera centre; disc = 1 − saturate(count / (0.4 · total)) over the depth samples within
// disc_radius px (step disc_step) of the vertex's depth pixel, count = samples nearer than the vertex
// by more than disc_tol_m (an occluding edge). 0 outside the depth image or behind the camera.
// weights[i * num_views + v].
__kernel void vertex_view_weights(__global const float4* vertices, __global const float4* normals, const int num_vertices,
                                  __constant const AtlasView* views, const int num_views,
                                  __global const float* depth, const float min_dot, const float exponent,
                                  const int disc_radius, const int disc_step, const float disc_tol_m,
                                  __global float* weights) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  const float3 p = vertices[i].xyz;
  const float3 n = normals[i].xyz;
  for (int v = 0; v < num_views; ++v) {
    __constant const AtlasView* view = &views[v];
    float w = 0.0f;
    const float d = dot(n, normalize(view->color_center.xyz - p));
    const float3 pd = atlas_apply(view->depth_rows[0], view->depth_rows[1], view->depth_rows[2], p);
    if (view->color_offset >= 0 && d >= min_dot && pd.z > 0.0f) {
      const int u = (int)floor(view->depth_cam.fx * pd.x / pd.z + view->depth_cam.cx + 0.5f);
      const int r = (int)floor(view->depth_cam.fy * pd.y / pd.z + view->depth_cam.cy + 0.5f);
      const int dw = view->depth_cam.width, dh = view->depth_cam.height;
      if (u >= 0 && r >= 0 && u < dw && r < dh) {
        __global const float* dm = depth + view->depth_offset;
        int count = 0, total = 0;
        for (int dy = -disc_radius; dy <= disc_radius; dy += disc_step) {
          for (int dx = -disc_radius; dx <= disc_radius; dx += disc_step) {
            ++total;
            const int x = u + dx, y = r + dy;
            if (x < 0 || y < 0 || x >= dw || y >= dh) continue;
            const float z = dm[y * dw + x];
            if (z > 0.0f && z < pd.z - disc_tol_m) ++count;
          }
        }
        const float disc = 1.0f - clamp((float)count / (0.4f * (float)total), 0.0f, 1.0f);
        w = disc * powr(d, 2.0f * exponent);  // w_n² (d ≥ min_dot ≥ 0: powr, not pow's sign cases)
      }
    }
    weights[i * num_views + v] = w;
  }
}

// One view's RGB bytes (num_pixels · 3 from `src`) as RGBA words at dst + dst_offset (alpha 255),
// so that a bilinear lookup in bake_squares is four 4-byte loads and one vector conversion each.
__kernel void pack_rgba(__global const uchar* src, const int num_pixels, __global uchar4* dst, const int dst_offset) {
  const int i = get_global_id(0);
  if (i >= num_pixels) return;
  dst[dst_offset + i] = (uchar4)(src[3 * i], src[3 * i + 1], src[3 * i + 2], 255);
}

// One work-item per pair square (rows_used · per_row of them; triangles 2p and 2p+1): per triangle,
// its corners, vertex weights and view mask are loaded once, then every texel it owns (A: i ≥ j,
// B: i < j) is coloured. A texel's barycentrics w.r.t. the render corners are clamped onto the
// triangle (texels outside it take the nearest edge's colour) and give a point x and a view weight
// w_v = Σ b_k w_{k,v}, over the triangle's views whose largest corner weight reaches min_relative ×
// the best view's. A view contributes when w_v > 0, x's depth pixel (nearest) is valid and within
// vis_tol_m of x's depth (visible, not occluded, not a hole), and x projects inside the colour
// image: bilinear RGB there. Σ w_v c_v / Σ w_v, or, when Σ w_v ≤ min_weight, the barycentric blend
// of the fused vertex colours (0xAABBGGRR; alpha 0 = none → grey 128). Squares past the last
// triangle, and B of an odd last pair, are black. atlas: W·H RGB bytes. At most 32 views.
// x is never formed: the camera maps are affine, so x's homogeneous pixel coordinates in the depth
// and colour cameras (K·[R|t]·x, intrinsics folded in) are the same barycentric blend of the
// corners', computed once per triangle and view; a texel divides by its own depth (perspective-
// correct). rgba: pack_rgba's words, at the views' colour_offset (in pixels here).
// Loop order: a triangle's texels go in chunks of ATLAS_CHUNK; per chunk the views are the outer
// loop, with the view's constants in registers, and the chunk's texels the inner one, 8 at a time
// in float8 / int8 lanes: branch-free (indices clamped, invalid lanes selected away), so PoCL's
// scalar work-item loop still runs 8-wide SIMD; only the depth and colour reads are per lane.
// rgba here is the same buffer as uint words (R in the low byte).
#define ATLAS_CHUNK 64
__kernel void bake_squares(__global const float4* vertices, __global const int* triangles, __global const uint* colors,
                           const int num_triangles, __global const float* weights, __constant const AtlasView* views,
                           const int num_views, __global const float* depth, __global const uint* rgba,
                           const int square, const int per_row, const int atlas_width, const float vis_tol_m,
                           const float min_weight, const float min_relative, const int num_squares,
                           __global uchar* atlas) {
  const int p = get_global_id(0);
  if (p >= num_squares) return;
  const int ox = (p % per_row) * square, oy = (p / per_row) * square;
  for (int side = 0; side < 2; ++side) {
    const int t = 2 * p + side;
    if (t >= num_triangles) {
      for (int j = 0; j < square; ++j)
        for (int i = side == 0 ? j : 0; i < (side == 0 ? square : j); ++i) {
          __global uchar* out = atlas + 3 * ((long)(oy + j) * atlas_width + ox + i);
          out[0] = 0;
          out[1] = 0;
          out[2] = 0;
        }
      continue;
    }
    const float2 c0 = atlas_corner(t, 0, square, per_row), c1 = atlas_corner(t, 1, square, per_row),
                 c2 = atlas_corner(t, 2, square, per_row);
    const float2 e1 = c1 - c0, e2 = c2 - c0;
    const float inv_den = 1.0f / (e1.x * e2.y - e1.y * e2.x);
    const int i0 = triangles[3 * t], i1 = triangles[3 * t + 1], i2 = triangles[3 * t + 2];
    const float3 v0 = vertices[i0].xyz, v1 = vertices[i1].xyz, v2 = vertices[i2].xyz;
    // The triangle's views: those with colour whose largest corner weight is positive and reaches
    // min_relative × the best view's (with w ∝ (n̂·v̂)^8 the rest add a few percent at most).
    float best = 0.0f;
    for (int v = 0; v < num_views; ++v)
      best = fmax(best, fmax(weights[i0 * num_views + v], fmax(weights[i1 * num_views + v], weights[i2 * num_views + v])));
    int active[ATLAS_MAX_VIEWS];
    int num_active = 0;
    for (int v = 0; v < num_views && best > 0.0f; ++v) {
      const float top = fmax(weights[i0 * num_views + v], fmax(weights[i1 * num_views + v], weights[i2 * num_views + v]));
      if (views[v].color_offset >= 0 && top > 0.0f && top >= min_relative * best) active[num_active++] = v;
    }
    const uint q0 = colors[i0], q1 = colors[i1], q2 = colors[i2];
    const float3 g = (float3)(128.0f);
    const float3 f0 = (q0 >> 24) ? (float3)(q0 & 255u, (q0 >> 8) & 255u, (q0 >> 16) & 255u) : g;
    const float3 f1 = (q1 >> 24) ? (float3)(q1 & 255u, (q1 >> 8) & 255u, (q1 >> 16) & 255u) : g;
    const float3 f2 = (q2 >> 24) ? (float3)(q2 & 255u, (q2 >> 8) & 255u, (q2 >> 16) & 255u) : g;
    // Owned texels row by row: A (side 0) i = j … S−1, B (side 1) i = 0 … j−1.
    int row = side, col = 0;
    while (row < square) {
      float tb1[ATLAS_CHUNK], tb2[ATLAS_CHUNK];
      float ar[ATLAS_CHUNK], ag[ATLAS_CHUNK], ab[ATLAS_CHUNK], wsum[ATLAS_CHUNK];
      int toff[ATLAS_CHUNK];
      int n = 0;
      for (; row < square && n < ATLAS_CHUNK; ++n) {
        const int i = side == 0 ? row + col : col;
        const float2 eq = (float2)((float)(ox + i) + 0.5f, (float)(oy + row) + 0.5f) - c0;
        float b1 = (eq.x * e2.y - eq.y * e2.x) * inv_den;
        float b2 = (e1.x * eq.y - e1.y * eq.x) * inv_den;
        float b0 = 1.0f - b1 - b2;
        if (b0 < 0.0f || b1 < 0.0f || b2 < 0.0f) {  // outside: onto the triangle
          b0 = fmax(b0, 0.0f);
          b1 = fmax(b1, 0.0f);
          b2 = fmax(b2, 0.0f);
          const float inv = 1.0f / (b0 + b1 + b2);
          b1 *= inv;
          b2 *= inv;
        }
        tb1[n] = b1;
        tb2[n] = b2;
        toff[n] = (oy + row) * atlas_width + ox + i;
        if (++col == (side == 0 ? square - row : row)) {
          col = 0;
          ++row;
        }
      }
      // Lanes past n (up to a multiple of 8) repeat corner 0 and are never written.
      const int n8 = (n + 7) & ~7;
      for (int k = 0; k < n8; ++k) {
        if (k >= n) tb1[k] = tb2[k] = 0.0f;
        ar[k] = ag[k] = ab[k] = wsum[k] = 0.0f;
      }
      for (int a = 0; a < num_active; ++a) {
        const int v = active[a];
        __constant const AtlasView* view = &views[v];
        const float3 w = (float3)(weights[i0 * num_views + v], weights[i1 * num_views + v], weights[i2 * num_views + v]);
        // Homogeneous pixel coordinates of the corners: depth (u + ½, v + ½, z), colour (u, v, z).
        const float3 kd = (float3)(view->depth_cam.fx, view->depth_cam.fy, 1.0f);
        const float3 od = (float3)(view->depth_cam.cx + 0.5f, view->depth_cam.cy + 0.5f, 0.0f);
        const float3 kc = (float3)(view->color_cam.fx, view->color_cam.fy, 1.0f);
        const float3 oc = (float3)(view->color_cam.cx, view->color_cam.cy, 0.0f);
        const float3 pd0 = atlas_apply(view->depth_rows[0], view->depth_rows[1], view->depth_rows[2], v0);
        const float3 pd1 = atlas_apply(view->depth_rows[0], view->depth_rows[1], view->depth_rows[2], v1);
        const float3 pd2 = atlas_apply(view->depth_rows[0], view->depth_rows[1], view->depth_rows[2], v2);
        const float3 pc0 = atlas_apply(view->color_rows[0], view->color_rows[1], view->color_rows[2], v0);
        const float3 pc1 = atlas_apply(view->color_rows[0], view->color_rows[1], view->color_rows[2], v1);
        const float3 pc2 = atlas_apply(view->color_rows[0], view->color_rows[1], view->color_rows[2], v2);
        const float3 hd0 = kd * pd0 + od * pd0.z, hd1 = kd * pd1 + od * pd1.z - hd0, hd2 = kd * pd2 + od * pd2.z - hd0;
        const float3 hc0 = kc * pc0 + oc * pc0.z, hc1 = kc * pc1 + oc * pc1.z - hc0, hc2 = kc * pc2 + oc * pc2.z - hc0;
        const int dw = view->depth_cam.width, dh = view->depth_cam.height;
        const int cw = view->color_cam.width, ch = view->color_cam.height;
        __global const float* dm = depth + view->depth_offset;
        __global const uint* cm = rgba + view->color_offset;
        const float fcw = (float)(cw - 1), fch = (float)(ch - 1);
        // 8 texels per step as float8 / int8 lanes; the image reads are per lane (gathers).
        for (int k = 0; k < n8; k += 8) {
          const float8 b1 = vload8(0, tb1 + k), b2 = vload8(0, tb2 + k), b0 = 1.0f - b1 - b2;
          const float8 wv = b0 * w.x + b1 * w.y + b2 * w.z;
          const float8 hz = hd0.z + b1 * hd1.z + b2 * hd2.z;
          const float8 izd = 1.0f / hz;
          const int8 du = convert_int8_sat_rtn((hd0.x + b1 * hd1.x + b2 * hd2.x) * izd);
          const int8 dv = convert_int8_sat_rtn((hd0.y + b1 * hd1.y + b2 * hd2.y) * izd);
          int8 ok = (wv > 0.0f) & (hz > 0.0f) & (du >= 0) & (dv >= 0) & (du < dw) & (dv < dh);
          const int8 di = clamp(dv, 0, dh - 1) * dw + clamp(du, 0, dw - 1);
          const float8 dz = (float8)(dm[di.s0], dm[di.s1], dm[di.s2], dm[di.s3], dm[di.s4], dm[di.s5], dm[di.s6], dm[di.s7]);
          ok &= (dz > 0.0f) & (fabs(dz - hz) <= vis_tol_m);
          const float8 cz = hc0.z + b1 * hc1.z + b2 * hc2.z;
          const float8 izc = 1.0f / cz;
          const float8 fu = (hc0.x + b1 * hc1.x + b2 * hc2.x) * izc, fv = (hc0.y + b1 * hc1.y + b2 * hc2.y) * izc;
          ok &= (cz > 0.0f) & (fu >= 0.0f) & (fv >= 0.0f) & (fu <= fcw) & (fv <= fch);
          const int8 u0 = clamp(convert_int8_sat_rtz(fu), 0, cw - 2), r0 = clamp(convert_int8_sat_rtz(fv), 0, ch - 2);
          const float8 zero = (float8)(0.0f);
          const float8 au = select(zero, fu - convert_float8(u0), ok), av = select(zero, fv - convert_float8(r0), ok);
          const float8 wk = select(zero, wv, ok);
          const int8 ci = r0 * cw + u0;
#define ATLAS_GATHER8(o) \
  (uint8)(cm[ci.s0 + (o)], cm[ci.s1 + (o)], cm[ci.s2 + (o)], cm[ci.s3 + (o)], cm[ci.s4 + (o)], cm[ci.s5 + (o)], \
          cm[ci.s6 + (o)], cm[ci.s7 + (o)])
          const uint8 q00 = ATLAS_GATHER8(0), q01 = ATLAS_GATHER8(1), q10 = ATLAS_GATHER8(cw), q11 = ATLAS_GATHER8(cw + 1);
#undef ATLAS_GATHER8
          // Bilinear per channel (RGBA words: R in the low byte).
          const float8 w00 = (1.0f - au) * (1.0f - av) * wk, w01 = au * (1.0f - av) * wk;
          const float8 w10 = (1.0f - au) * av * wk, w11 = au * av * wk;
#define ATLAS_CHANNEL(s) \
  (w00 * convert_float8((q00 >> (s)) & 255u) + w01 * convert_float8((q01 >> (s)) & 255u) + \
   w10 * convert_float8((q10 >> (s)) & 255u) + w11 * convert_float8((q11 >> (s)) & 255u))
          vstore8(vload8(0, ar + k) + ATLAS_CHANNEL(0), 0, ar + k);
          vstore8(vload8(0, ag + k) + ATLAS_CHANNEL(8), 0, ag + k);
          vstore8(vload8(0, ab + k) + ATLAS_CHANNEL(16), 0, ab + k);
#undef ATLAS_CHANNEL
          vstore8(vload8(0, wsum + k) + wk, 0, wsum + k);
        }
      }
      for (int k = 0; k < n; ++k) {
        const float b1 = tb1[k], b2 = tb2[k], b0 = 1.0f - b1 - b2;
        const float3 c = wsum[k] > min_weight ? (float3)(ar[k], ag[k], ab[k]) / wsum[k] : b0 * f0 + b1 * f1 + b2 * f2;
        __global uchar* out = atlas + 3 * (long)toff[k];
        out[0] = (uchar)clamp(c.x + 0.5f, 0.0f, 255.0f);
        out[1] = (uchar)clamp(c.y + 0.5f, 0.0f, 255.0f);
        out[2] = (uchar)clamp(c.z + 0.5f, 0.0f, 255.0f);
      }
    }
  }
}
