// Depth map → vertex map in the depth camera's frame. One work-item per pixel.
//   depth:  #height by #width, ushort counts (metres = count * unit_m), 0 = no data
//   vertex: #height by #width float4 (x, y, z, 1) in metres; invalid pixels (0, 0, 0, 0)
__kernel void depth_to_vertex(__global const ushort* depth, __constant const CameraParams* cam,
                              __global float4* vertex) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  if (x >= cam->width || y >= cam->height) return;
  const int i = y * cam->width + x;
  const ushort count = depth[i];
  const float z = (float)count * cam->unit_m;
  if (count == 0 || z < cam->min_depth_m || z > cam->max_depth_m) {
    vertex[i] = HOLOCAP_INVALID_VERTEX;
    return;
  }
  const float3 p = camera_unproject(cam, (float)x, (float)y, z);
  vertex[i] = (float4)(p, 1.0f);
}
