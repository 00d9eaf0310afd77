# holocap scan: rigid scanning with one moving sensor. Every key is optional; these are the
# defaults. Override any on the command line: holocap scan ... --set fusion.voxel_m=0.01
# sensor: kinect                 # the rig sensor to scan with (default: the first)
fusion:
  voxel_m: 0.005                 # 5 mm voxels (algorithm.md §12)
  truncation_m: 0.025            # μ ≈ 5 voxels
  max_weight: 128                # running-average cap
  max_bricks: 32768              # brick pool: 32768 × 512 voxels × 12 B = 192 MiB
  allocation_stride: 2           # bricks from the bands of every 2nd pixel in x and y (1: every pixel)
views:
  bilateral: true                # 5×5 bilateral, σ_d 2 cm, σ_s 2 px (algorithm.md §2.1)
  use_masks: true
tracking:
  iterations: [10, 5, 4]         # Gauss–Newton iterations per pyramid level, finest first
  photometric_weight: 0.1        # dense intensity term relative to point-to-plane ICP
  min_inliers: 300               # fewer ICP inliers: tracking lost
  min_eigenvalue_ratio: 1.0e-4   # λmin/λmax of the 6×6 system below this: degenerate, lost
raycast:
  min_depth_m: 0.1
  max_depth_m: 8.0
streaming:                       # unbounded scans with a bounded pool (fusion/brick_streamer.h)
  enabled: true
  active_radius_m: 4.0           # bricks farther from the sensor wait in host memory
  high_water: 0.75               # stream when the pool is fuller than this
  low_water: 0.6                 # a room wholly within the radius: keep the bricks nearest the view up to this fill
  focus_ahead_m: 2.0             # ... nearest the point this far along the optical axis
  reload_distance_m: 0.5         # ... or after this much motion while bricks wait on the host
