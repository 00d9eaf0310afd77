// Embedded-deformation warp of points and normals (solver/warp_mesh.cc), algorithm.md §4:
//   ṽ = G · Σ_k w_k [R_k (v − g_k) + g_k + t_k],   ñ = normalize(G.R · Σ_k w_k R_k n)
// over the (up to) 4 skinning slots of each point; a slot with node id < 0 is unused. A point with
// no used slot (Σ w = 0) moves by G only, as fusion::WarpPoint does. One work-item per point.
//
// Layouts (all plain buffers, so the non-rigid solver can pass the node transforms it owns):
//   node_positions     #nodes float4 (g_k, w ignored)
//   node_rotations     #nodes × 9 float, R_k row-major
//   node_translations  #nodes float4 (t_k, w ignored)
//   global_rt          12 float, G = [R | T] row-major 3×4
//   skin_nodes         #points int4 node ids (−1 unused), skin_weights #points float4
//   points/normals     #points float4; outputs written with w = points.w / 0
// `warp_normals` = 0 skips the normal inputs and outputs (they may alias `points`/`warped_points`).
#pragma OPENCL FP_CONTRACT OFF

static inline float3 rotate_row_major(__global const float* r, float3 v) {
  return (float3)(r[0] * v.x + r[1] * v.y + r[2] * v.z, r[3] * v.x + r[4] * v.y + r[5] * v.z,
                  r[6] * v.x + r[7] * v.y + r[8] * v.z);
}

__kernel void warp_mesh(__global const float4* node_positions, __global const float* node_rotations,
                        __global const float4* node_translations, __global const float* global_rt,
                        __global const int4* skin_nodes, __global const float4* skin_weights,
                        __global const float4* points, __global const float4* normals, const int num_points,
                        const int warp_normals, __global float4* warped_points, __global float4* warped_normals) {
  const int i = get_global_id(0);
  if (i >= num_points) return;
  const float4 p4 = points[i];
  const float3 v = p4.xyz;
  const int ids[4] = {skin_nodes[i].x, skin_nodes[i].y, skin_nodes[i].z, skin_nodes[i].w};
  const float ws[4] = {skin_weights[i].x, skin_weights[i].y, skin_weights[i].z, skin_weights[i].w};
  float3 n = (float3)(0.0f);
  if (warp_normals) n = normals[i].xyz;
  float3 blended = (float3)(0.0f);
  float3 blended_n = (float3)(0.0f);
  float total = 0.0f;
  for (int s = 0; s < 4; ++s) {
    const int k = ids[s];
    if (k < 0) continue;
    const float w = ws[s];
    const float3 g = node_positions[k].xyz;
    __global const float* r = node_rotations + 9 * k;
    blended += w * (rotate_row_major(r, v - g) + g + node_translations[k].xyz);
    if (warp_normals) blended_n += w * rotate_row_major(r, n);
    total += w;
  }
  if (total <= 0.0f) blended = v;
  const float3 out = (float3)(global_rt[0] * blended.x + global_rt[1] * blended.y + global_rt[2] * blended.z + global_rt[3],
                              global_rt[4] * blended.x + global_rt[5] * blended.y + global_rt[6] * blended.z + global_rt[7],
                              global_rt[8] * blended.x + global_rt[9] * blended.y + global_rt[10] * blended.z + global_rt[11]);
  warped_points[i] = (float4)(out, p4.w);
  if (!warp_normals) return;
  if (dot(blended_n, blended_n) == 0.0f) blended_n = n;
  const float3 gn = (float3)(global_rt[0] * blended_n.x + global_rt[1] * blended_n.y + global_rt[2] * blended_n.z,
                             global_rt[4] * blended_n.x + global_rt[5] * blended_n.y + global_rt[6] * blended_n.z,
                             global_rt[8] * blended_n.x + global_rt[9] * blended_n.y + global_rt[10] * blended_n.z);
  const float len2 = dot(gn, gn);
  warped_normals[i] = (float4)(len2 > 0.0f ? gn * rsqrt(len2) : gn, 0.0f);
}
