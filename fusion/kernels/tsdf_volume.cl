// Housekeeping of the TSDF pool (fusion/tsdf_volume.cc).

// Every voxel back to "never observed": tsdf 1, weight 0, no colour. One work-item per voxel.
__kernel void reset_voxels(__global Voxel* voxels, const int count) {
  const int i = get_global_id(0);
  if (i >= count) return;
  Voxel v;
  v.tsdf = 1.0f;
  v.weight = 0.0f;
  v.color = 0u;
  voxels[i] = v;
}
