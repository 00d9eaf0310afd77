// Photometric refinement of the output mesh (atlas/photometric_refine.h): per-vertex photo-consistent
// offsets along the normal, Jacobi smoothing over the mesh edges, and the move. Host twin:
// atlas/photometric_refine.cc; reference: tests/reference/atlas_reference.cc
// (ReferencePhotometricTargets, ReferenceSmoothOffsets). AtlasView: atlas_view.clh.

#define REFINE_MAX_STEPS 16

// Bilinear RGB of a view's RGBA words at colour pixel (fu, fv) (pixel centres at integers); false
// outside [0, w − 1] × [0, h − 1].
static inline bool refine_sample(__global const uint* cm, const int cw, const int ch, const float fu, const float fv,
                                 float3* out) {
  if (!(fu >= 0.0f && fv >= 0.0f && fu <= (float)(cw - 1) && fv <= (float)(ch - 1))) return false;
  const int u0 = clamp((int)fu, 0, cw - 2), r0 = clamp((int)fv, 0, ch - 2);
  const float au = fu - (float)u0, av = fv - (float)r0;
  const uint q00 = cm[r0 * cw + u0], q01 = cm[r0 * cw + u0 + 1], q10 = cm[(r0 + 1) * cw + u0],
             q11 = cm[(r0 + 1) * cw + u0 + 1];
  const float3 c00 = (float3)(q00 & 255u, (q00 >> 8) & 255u, (q00 >> 16) & 255u);
  const float3 c01 = (float3)(q01 & 255u, (q01 >> 8) & 255u, (q01 >> 16) & 255u);
  const float3 c10 = (float3)(q10 & 255u, (q10 >> 8) & 255u, (q10 >> 16) & 255u);
  const float3 c11 = (float3)(q11 & 255u, (q11 >> 8) & 255u, (q11 >> 16) & 255u);
  *out = (1.0f - av) * ((1.0f - au) * c00 + au * c01) + av * ((1.0f - au) * c10 + au * c11);
  return true;
}

// The colour camera's rotation applied to a direction.
static inline float3 refine_rotate(__constant const AtlasView* view, const float3 d) {
  return (float3)(dot(view->color_rows[0].xyz, d), dot(view->color_rows[1].xyz, d), dot(view->color_rows[2].xyz, d));
}

// The photo-consistency cost at offset index k (t = k · range / steps along n̂): over the 5 patch
// points, the weighted variance of the visible views' colours, summed. Per view the homogeneous
// colour-pixel coordinates are affine in the point, so a point's are h0 + k·hn ± h1 or ± h2
// (intrinsics folded in). −1 when a point is behind a colour camera or outside its image. With
// contrast non-null: the largest step from the centre's mean colour to another patch point's.
static float refine_cost(const int k, const int nvis, const int* vis, const float* vw, const float3* h0,
                         const float3* hn, const float3* h1, const float3* h2, __constant const AtlasView* views,
                         __global const uint* rgba, float* contrast) {
  float c = 0.0f;
  float3 centre = (float3)(0.0f);
  float3 cols[ATLAS_MAX_VIEWS];
  for (int q = 0; q < 5; ++q) {
    // Patch point q: the centre, then ±patch_m along t1, then along t2.
    const float sq = q == 0 ? 0.0f : ((q & 1) ? 1.0f : -1.0f);
    const float3* hq = q <= 2 ? h1 : h2;
    float3 sum = (float3)(0.0f);
    float ws = 0.0f;
    for (int a = 0; a < nvis; ++a) {
      __constant const AtlasView* view = &views[vis[a]];
      const float3 h = h0[a] + (float)k * hn[a] + sq * hq[a];
      if (!(h.z > 0.0f)) return -1.0f;
      const float iz = 1.0f / h.z;
      if (!refine_sample(rgba + view->color_offset, view->color_cam.width, view->color_cam.height, h.x * iz, h.y * iz,
                         &cols[a]))
        return -1.0f;
      sum += vw[a] * cols[a];
      ws += vw[a];
    }
    const float3 mean = sum / ws;
    float var = 0.0f;
    for (int a = 0; a < nvis; ++a) {
      const float3 e = cols[a] - mean;
      var += vw[a] * dot(e, e);
    }
    c += var / ws;
    if (contrast != 0) {
      if (q == 0) centre = mean;
      else *contrast = fmax(*contrast, length(mean - centre));
    }
  }
  return c;
}

// One work-item per vertex: target[i] = (offset in metres, confidence), (0, 0) when the vertex has
// no distinct photo-consistent offset (see the header for the rule). Coarse to fine: t = 0 first
// (its patch gives the contrast, and a textureless vertex stops there: most of them), then every
// second offset over the range; the minimum of those must be inside it and distinct against their
// median; then its two neighbouring offsets and a parabola through the three. 2 ≤ steps ≤
// REFINE_MAX_STEPS. The per-view private arrays (ATLAS_MAX_VIEWS entries, about 2.8 KB per
// work-item) suit PoCL; on a GPU they would spill, and a cap at the rig's 8 visible views is the
// natural form there (no GPU has been lent to measure it).
__kernel void photometric_offsets(__global const float4* vertices, __global const float4* normals, const int num_vertices,
                                  __constant const AtlasView* views, const int num_views,
                                  __global const float* depth, __global const uint* rgba, const float vis_tol_m,
                                  const float min_dot, const float range_m, const int steps, const float patch_m,
                                  const float min_contrast, const float min_distinct, const int min_views,
                                  __global float2* target) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  target[i] = (float2)(0.0f, 0.0f);
  const float3 p = vertices[i].xyz;
  const float3 n = normals[i].xyz;
  int vis[ATLAS_MAX_VIEWS];
  float vw[ATLAS_MAX_VIEWS];
  int nvis = 0;
  for (int v = 0; v < num_views; ++v) {
    __constant const AtlasView* view = &views[v];
    if (view->color_offset < 0) continue;
    const float d = dot(n, normalize(view->color_center.xyz - p));
    if (!(d >= min_dot)) continue;
    const float3 pd = atlas_apply(view->depth_rows[0], view->depth_rows[1], view->depth_rows[2], p);
    if (!(pd.z > 0.0f)) continue;
    const int u = (int)floor(view->depth_cam.fx * pd.x / pd.z + view->depth_cam.cx + 0.5f);
    const int r = (int)floor(view->depth_cam.fy * pd.y / pd.z + view->depth_cam.cy + 0.5f);
    if (u < 0 || r < 0 || u >= view->depth_cam.width || r >= view->depth_cam.height) continue;
    const float dz = depth[view->depth_offset + r * view->depth_cam.width + u];
    if (!(dz > 0.0f) || fabs(dz - pd.z) > vis_tol_m) continue;
    vis[nvis] = v;
    vw[nvis] = d * d;
    ++nvis;
  }
  if (nvis < min_views) return;
  float3 t1 = fabs(n.x) > fabs(n.z) ? (float3)(-n.y, n.x, 0.0f) : (float3)(0.0f, -n.z, n.y);
  t1 = normalize(t1);
  const float3 t2 = cross(n, t1);
  float3 h0[ATLAS_MAX_VIEWS], hn[ATLAS_MAX_VIEWS], h1[ATLAS_MAX_VIEWS], h2[ATLAS_MAX_VIEWS];
  const float step_m = range_m / (float)steps;
  for (int a = 0; a < nvis; ++a) {
    __constant const AtlasView* view = &views[vis[a]];
    const float3 kc = (float3)(view->color_cam.fx, view->color_cam.fy, 1.0f);
    const float3 oc = (float3)(view->color_cam.cx, view->color_cam.cy, 0.0f);
    const float3 pc = atlas_apply(view->color_rows[0], view->color_rows[1], view->color_rows[2], p);
    const float3 dn = refine_rotate(view, step_m * n), d1 = refine_rotate(view, patch_m * t1),
                 d2 = refine_rotate(view, patch_m * t2);
    h0[a] = kc * pc + oc * pc.z;
    hn[a] = kc * dn + oc * dn.z;
    h1[a] = kc * d1 + oc * d1.z;
    h2[a] = kc * d2 + oc * d2.z;
  }
  float cost[2 * REFINE_MAX_STEPS + 1];
  float contrast = 0.0f;
  cost[steps] = refine_cost(0, nvis, vis, vw, h0, hn, h1, h2, views, rgba, &contrast);
  if (cost[steps] < 0.0f || contrast < min_contrast) return;
  const int kmax = steps & ~1;  // the largest even offset index in range
  for (int k = 2; k <= kmax; k += 2) {
    cost[steps + k] = refine_cost(k, nvis, vis, vw, h0, hn, h1, h2, views, rgba, 0);
    cost[steps - k] = refine_cost(-k, nvis, vis, vw, h0, hn, h1, h2, views, rgba, 0);
    if (cost[steps + k] < 0.0f || cost[steps - k] < 0.0f) return;
  }
  int best = 0;  // an even offset index in [−kmax, kmax]
  for (int k = -kmax; k <= kmax; k += 2)
    if (cost[steps + k] < cost[steps + best]) best = k;
  if (best == -kmax || best == kmax) return;  // the minimum at the end of the range: beyond it, unknown
  // The median of the coarse costs by counting: the value with m/2 of them below it.
  const int m = kmax + 1;
  float med = cost[steps];
  for (int k = -kmax; k <= kmax; k += 2) {
    int below = 0, equal = 0;
    for (int j = -kmax; j <= kmax; j += 2) {
      below += cost[steps + j] < cost[steps + k];
      equal += cost[steps + j] == cost[steps + k];
    }
    if (below <= m / 2 && below + equal > m / 2) {
      med = cost[steps + k];
      break;
    }
  }
  const float distinct = (med - cost[steps + best]) / (med + 1e-3f);
  if (!(distinct >= min_distinct)) return;
  const float a = refine_cost(best - 1, nvis, vis, vw, h0, hn, h1, h2, views, rgba, 0);
  const float c = refine_cost(best + 1, nvis, vis, vw, h0, hn, h1, h2, views, rgba, 0);
  if (a < 0.0f || c < 0.0f) return;
  const float b = cost[steps + best];
  float t = (float)best;
  const float den = a - 2.0f * b + c;
  if (den > 0.0f) t += clamp(0.5f * (a - c) / den, -1.0f, 1.0f);
  target[i] = (float2)(step_m * t, distinct);
}

// One Jacobi sweep of min Σ c_v (o_v − t_v)² + λ Σ_edges (o_u − o_v)²:
// out_v = (c_v t_v + λ Σ_u in_u) / (c_v + λ deg_v); 0 for an isolated vertex without a target.
__kernel void smooth_offsets(__global const float2* target, __global const int* start, __global const int* neighbours,
                             const int num_vertices, const float lambda, __global const float* in,
                             __global float* out) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  const float2 tc = target[i];
  float num = tc.y * tc.x, den = tc.y;
  for (int j = start[i]; j < start[i + 1]; ++j) {
    num += lambda * in[neighbours[j]];
    den += lambda;
  }
  out[i] = den > 0.0f ? num / den : 0.0f;
}

// vertices[i] += clamp(offsets[i], ±range_m) · n̂_i.
__kernel void apply_offsets(__global float4* vertices, __global const float4* normals, __global const float* offsets,
                            const int num_vertices, const float range_m) {
  const int i = get_global_id(0);
  if (i >= num_vertices) return;
  const float o = clamp(offsets[i], -range_m, range_m);
  float4 p = vertices[i];
  p.xyz += o * normals[i].xyz;
  vertices[i] = p;
}
