// The per-triangle atlas of algorithm.md §14: per-vertex view weights, then one work-item per
// texel that blends every colour camera which sees the texel. Host twin: atlas/atlas_baker.cc;
// layout: atlas/atlas_layout.h; reference: tests/reference/atlas_reference.cc.

// One depth + colour view (host twin AtlasView in atlas_baker.cc, 224 bytes).
typedef struct {
  float4 color_rows[3];    // world → colour camera (3×4, translation in .w)
  float4 depth_rows[3];    // world → depth camera
  float4 color_center;     // colour camera centre, world (xyz)
  CameraParams color_cam;  // pinhole: BuildViews undistorted the colour image
  CameraParams depth_cam;
  int color_offset;        // first pixel of this view's RGBA words in the packed colour; −1 = no colour
  int depth_offset;        // first float of this view's depth (metres, 0 invalid) in the packed depth
  int pad0, pad1;
} AtlasView;

static inline float3 atlas_apply(const float4 r0, const float4 r1, const float4 r2, const float3 p) {
  return (float3)(dot(r0.xyz, p) + r0.w, dot(r1.xyz, p) + r1.w, dot(r2.xyz, p) + r2.w);
}

#define ATLAS_INSET 0.125f
#define ATLAS_MAX_VIEWS 32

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
// x is never formed: the camera maps are affine, so x's depth- and colour-camera coordinates are
// the same barycentric blend of the corners' (p = P0 + b1 (P1 − P0) + b2 (P2 − P0)), projected once
// per triangle and view. rgba: pack_rgba's words, at the views' colour_offset (in pixels here).
__kernel void bake_squares(__global const float4* vertices, __global const int* triangles, __global const uint* colors,
                           const int num_triangles, __global const float* weights, __constant const AtlasView* views,
                           const int num_views, __global const float* depth, __global const uchar4* rgba,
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
        for (int i = 0; i < square; ++i) {
          if ((i >= j) != (side == 0)) continue;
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
    // The triangle's views: those whose largest corner weight reaches min_relative × the best
    // view's (with w ∝ (n̂·v̂)^8 the rest add a few percent at most), corner weights hoisted, and
    // the corners in each active view's depth and colour camera.
    float best = 0.0f;
    for (int v = 0; v < num_views; ++v)
      best = fmax(best, fmax(weights[i0 * num_views + v], fmax(weights[i1 * num_views + v], weights[i2 * num_views + v])));
    int active[ATLAS_MAX_VIEWS];
    float3 aw[ATLAS_MAX_VIEWS];
    float3 d0[ATLAS_MAX_VIEWS], d1[ATLAS_MAX_VIEWS], d2[ATLAS_MAX_VIEWS];  // depth camera: P0, P1 − P0, P2 − P0
    float3 k0c[ATLAS_MAX_VIEWS], k1c[ATLAS_MAX_VIEWS], k2c[ATLAS_MAX_VIEWS];  // colour camera
    int num_active = 0;
    for (int v = 0; v < num_views && best > 0.0f; ++v) {
      const float3 w = (float3)(weights[i0 * num_views + v], weights[i1 * num_views + v], weights[i2 * num_views + v]);
      if (fmax(w.x, fmax(w.y, w.z)) >= min_relative * best) {
        __constant const AtlasView* view = &views[v];
        const float3 pd0 = atlas_apply(view->depth_rows[0], view->depth_rows[1], view->depth_rows[2], v0);
        const float3 pc0 = atlas_apply(view->color_rows[0], view->color_rows[1], view->color_rows[2], v0);
        active[num_active] = v;
        aw[num_active] = w;
        d0[num_active] = pd0;
        d1[num_active] = atlas_apply(view->depth_rows[0], view->depth_rows[1], view->depth_rows[2], v1) - pd0;
        d2[num_active] = atlas_apply(view->depth_rows[0], view->depth_rows[1], view->depth_rows[2], v2) - pd0;
        k0c[num_active] = pc0;
        k1c[num_active] = atlas_apply(view->color_rows[0], view->color_rows[1], view->color_rows[2], v1) - pc0;
        k2c[num_active] = atlas_apply(view->color_rows[0], view->color_rows[1], view->color_rows[2], v2) - pc0;
        ++num_active;
      }
    }
    const uint q0 = colors[i0], q1 = colors[i1], q2 = colors[i2];
    const float3 g = (float3)(128.0f);
    const float3 f0 = (q0 >> 24) ? (float3)(q0 & 255u, (q0 >> 8) & 255u, (q0 >> 16) & 255u) : g;
    const float3 f1 = (q1 >> 24) ? (float3)(q1 & 255u, (q1 >> 8) & 255u, (q1 >> 16) & 255u) : g;
    const float3 f2 = (q2 >> 24) ? (float3)(q2 & 255u, (q2 >> 8) & 255u, (q2 >> 16) & 255u) : g;
    for (int j = 0; j < square; ++j) {
      for (int i = 0; i < square; ++i) {
        if ((i >= j) != (side == 0)) continue;
        const float2 eq = (float2)((float)(ox + i) + 0.5f, (float)(oy + j) + 0.5f) - c0;
        float b1 = (eq.x * e2.y - eq.y * e2.x) * inv_den;
        float b2 = (e1.x * eq.y - e1.y * eq.x) * inv_den;
        float b0 = 1.0f - b1 - b2;
        if (b0 < 0.0f || b1 < 0.0f || b2 < 0.0f) {  // outside: onto the triangle
          b0 = fmax(b0, 0.0f);
          b1 = fmax(b1, 0.0f);
          b2 = fmax(b2, 0.0f);
          const float inv = 1.0f / (b0 + b1 + b2);
          b0 *= inv;
          b1 *= inv;
          b2 *= inv;
        }
        float4 acc = (float4)(0.0f);
        float wsum = 0.0f;
        for (int a = 0; a < num_active; ++a) {
          const float wv = b0 * aw[a].x + b1 * aw[a].y + b2 * aw[a].z;
          if (!(wv > 0.0f)) continue;
          __constant const AtlasView* view = &views[active[a]];
          const float3 pd = d0[a] + b1 * d1[a] + b2 * d2[a];
          if (!(pd.z > 0.0f)) continue;
          const float izd = 1.0f / pd.z;
          const int du = (int)floor(view->depth_cam.fx * pd.x * izd + view->depth_cam.cx + 0.5f);
          const int dv = (int)floor(view->depth_cam.fy * pd.y * izd + view->depth_cam.cy + 0.5f);
          if (du < 0 || dv < 0 || du >= view->depth_cam.width || dv >= view->depth_cam.height) continue;
          const float dz = depth[view->depth_offset + dv * view->depth_cam.width + du];
          if (!(dz > 0.0f) || fabs(dz - pd.z) > vis_tol_m) continue;
          const float3 pc = k0c[a] + b1 * k1c[a] + b2 * k2c[a];
          if (!(pc.z > 0.0f)) continue;
          const float izc = 1.0f / pc.z;
          const float fu = view->color_cam.fx * pc.x * izc + view->color_cam.cx;
          const float fv = view->color_cam.fy * pc.y * izc + view->color_cam.cy;
          const int cw = view->color_cam.width, ch = view->color_cam.height;
          if (!(fu >= 0.0f && fv >= 0.0f && fu <= (float)(cw - 1) && fv <= (float)(ch - 1))) continue;
          const int u0 = min((int)fu, cw - 2), r0 = min((int)fv, ch - 2);
          const float au = fu - (float)u0, av = fv - (float)r0;
          __global const uchar4* px = rgba + view->color_offset + r0 * cw + u0;
          const float4 top = mix(convert_float4(px[0]), convert_float4(px[1]), au);
          const float4 bottom = mix(convert_float4(px[cw]), convert_float4(px[cw + 1]), au);
          acc += wv * mix(top, bottom, av);
          wsum += wv;
        }
        const float3 col = wsum > min_weight ? acc.xyz / wsum : b0 * f0 + b1 * f1 + b2 * f2;
        __global uchar* out = atlas + 3 * ((long)(oy + j) * atlas_width + ox + i);
        out[0] = (uchar)clamp(col.x + 0.5f, 0.0f, 255.0f);
        out[1] = (uchar)clamp(col.y + 0.5f, 0.0f, 255.0f);
        out[2] = (uchar)clamp(col.z + 0.5f, 0.0f, 255.0f);
      }
    }
  }
}
