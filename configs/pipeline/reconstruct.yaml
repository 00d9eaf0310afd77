# holocap reconstruct: non-rigid capture of a multi-view sequence (server/pipeline.h frame flow).
# Every key is optional; these are the defaults. Override on the command line:
#   holocap reconstruct ... --set key_frame.rekey_error=0.2
fusion:
  voxel_m: 0.005                 # 5 mm voxels, key and data volumes (algorithm.md §12)
  truncation_m: 0.025            # μ = 2.5 cm (F4D fusion_mu); also the §8 residual's μ
  max_weight: 128                # running-average cap
  color_max_weight: 0.5          # colour's old value weighs min(W, this): colour follows the last frame
  max_bricks: 16384              # per volume: 16384 × 512 voxels × 12 B = 96 MiB (key and data)
  allocation_stride: 1           # every pixel's band (2: every 2nd pixel, faster, no better at 320×288)
views:
  bilateral: true                # 5×5 bilateral, σ_d 2 cm, σ_s 2 px (§2.1)
  use_masks: true                # depth outside the foreground masks is dropped
graph:
  node_spacing_m: 0.04           # ED node cubes (§3, F4D ed_nodes_res)
  max_nodes: 4000                # above it the spacing doubles (F4D ED_NODES_NUM_MAX)
  heat_skinning: true            # §9 heat-diffusion skinning of the key mesh
  geodesic_ratio: 0              # ≥ 1: drop node edges whose path along the key mesh exceeds this × the chord
                                 #   (align uses 2; in reconstruct mixed: docs/benchmarks.md, "#5 geodesic graph")
tracking:
  correspondences: learned       # none | prediction | learned (configs/models/corr.bin, issue #11)
  source_weight: 3               # the source's pairs weigh this × their confidence × the data weight
  refresh_source: false          # true: re-query the source before each forward iteration
  learned:                       # the learned source's run-time matching (solver/learned_correspondence_source.h)
    ratio: 0.85                  # nearest / second-nearest embedding distance below this (training scores at 0.7)
    gate_m: 0.20                 # data within this distance of the predicted key position
    normal_gate: 0.5             # ñ·n_d above this
    mutual: true                 # mutual nearest neighbours only
    consistency_radius_m: 0.15   # pairwise-consistency filter (0: off): pairs whose key points lie this close
    consistency_tol_m: 0.015     #   must keep their distance to within this
    consistency_rel: 0.05        #   plus 5 % of it
    consistency_support: 2       #   agreeing neighbours a pair needs (and at least half of them)
  recovery:                      # retry a poorly fitting solve (solver/non_rigid_matching.h, step 6)
    min_fit: 0                   # retry below this share of data within fit_gate_m (0: off; holocap
                                 #   align uses 0.975: on the fast take always-on gained 1.4 % for
                                 #   1.8× the track time, so tracking leaves it off)
    fit_gate_m: 0.01             # a data point is explained within this of the warped surface
    margin: 0.002                # the retry is kept if its fit is higher by more than this
    source_weight: 10            # the retry's weight on the source pairs
    forward: 6                   # the retry's schedule
    backward: 2
    final: 2
    pairs: 0                     # > 0: also a retry that first solves this many LM iterations on the
                                 #   source pairs and ARAP alone; the better fit is kept (holocap align: 4)
  forward: 3                     # LM iterations per pass (§7: 3 forward, 2 backward, 2 final)
  backward: 2
  final: 2
  solver_vertex_stride: 6        # every n-th key-mesh vertex enters the solve (6: same accuracy
                                 #   as 2 on CesiumMan at a quarter of the solve time)
  data_stride_px: 2              # data cloud: every n-th pixel in x and y
  rigid_iterations: 10           # multi-view rigid ICP before the non-rigid passes
  pcg_iterations: 30             # PCG iterations per LM step on the device (10 before 2026-12-23:
                                 #   30 solves CesiumMan as well or better for +40 ms per frame)
  hull_weight: 0                 # λ_h of the visual-hull term for unobserved key vertices (§5.2; 0:
                                 #   off). F4D's 0.039 with radius 7 halves the p99.9 error of the
                                 #   full-rig walk but raises its p95 2 % and lowers completeness
                                 #   0.2 points (docs/benchmarks.md "#5 visual hull and colour term")
  hull_radius_px: 7              # the hull images' box-filter radius at the data level (1 … 7; 4 hurt
                                 #   the full rig's 640×576 views, 4 and 7 did alike at 320×288)
  color_weight: 0                # λ_col of the dense colour term (§5.4; 0: off; 3.9 was neutral)
  color_tau: 0.1                 # its robust τ, in luminance
  backward_distance_gate_m: 0.05 # backward pass: a data point claims its nearest warped key vertex
                                 #   within this (μ_align, §5.1; holocap align tries 0.20 as a second
                                 #   hypothesis; here, on the fast take, 0.20 gave 0.848 / 2.387 mm
                                 #   against 0.843 / 2.375)
warp_fusion:
  same_surface_min: 0.8          # C of the same-surface test (§10.3, eq. 10)
  association_m: 0.010           # pixel ↔ warped key vertex association (§10.3, 10 mm)
  free_space_weight: 0.5         # weight of a free-space observation in key fusion
  replace_residual: 0.7          # §8: voxels whose nodes reach this are reset and not warped
  edge_min: 0.5                  # §11 distorted-cube test: warped edge in [0.5, 2] voxels …
  edge_max: 2.0                  # … and no flipped tetrahedron
  warped_weight_scale: 1.0       # weight of warped key content against the current depth
key_frame:
  rekey_error: 0.15              # fraction of observed key vertices with residual >= 0.7:
                                 #   at or above it the frame is DEGRADED and becomes the new key
  lost_error: 0.5                # at or above it (or a failed solve) the frame is LOST and the
                                 #   key is re-initialised from its depth
  min_key_vertices: 200          # a smaller key mesh cannot be tracked
output:
  max_triangles: 0               # > 0: OpenMesh decimation of each output mesh to this budget
                                 #   (the tracker's key mesh is never simplified)
  texture: true                  # per-triangle atlas for --format glb|obj (ply keeps vertex colour)
refine:                          # photometric refinement of each output mesh (atlas/photometric_refine.h)
  enabled: true                  # every format; export does not refine again unless --refine on
  range_m: 0.006                 # search ±6 mm along the normal; also the largest move
  steps: 6                       # offsets per side (13 in all, 1 mm apart)
  patch_m: 0.002                 # the 5-point patch's tangent half-width
  min_contrast: 5                # sRGB levels of colour step in the patch: textureless → no target
  min_distinctness: 0.2          # (median − min) / median of the photo-consistency cost curve
  min_normal_dot: 0.3            # views more oblique than ~73° are not compared
  visibility_tolerance_m: 0.015  # |depth − z| within this: the view sees the vertex (as the atlas)
  min_views: 2
  smooth_weight: 2.0             # per mesh edge, against a target's confidence in (0, 1]
  smooth_iterations: 30          # Jacobi sweeps on the device
atlas:
  square_texels: 8               # S: a triangle pair's square (§14; 3DT-R 5 HQ / 16 LQ / 32 default)
  atlas_size: 0                  # 0: sized to the mesh (50k triangles → 2048×1024)
  max_atlas_size: 8192
  normal_exponent: 4             # w_n = max(0, n·v)^k; the view weight is disc · w_n² (3DT-R)
  min_normal_dot: 0.1            # w_n = 0 below
  visibility_tolerance_m: 0.015  # a texel is visible in a view when |depth − z| is within this
  discontinuity_radius_px: 2     # occluding depth samples within this radius lower the weight
  discontinuity_step_px: 2
  discontinuity_tolerance_m: 0.02
  min_relative_weight: 0.05      # a triangle skips views below this fraction of its best view's
                                 #   weight (0 for coarse meshes: see atlas/atlas_baker.h)
detail:                          # the 2.5D detail layer (§13, fusion/detail_layer.h; --detail on|off)
  enabled: false                 # off until issue #12's targets hold (docs/benchmarks.md)
  samples: 13                    # S samples per depth pixel along its ray (§13: 11–15) …
  spacing_m: 0.002               # … 2 mm apart, centred on the coarse mesh's depth d̄
  truncation_m: 0.006            # μ of the detail TSDF
  max_weight: 32                 # running-average cap (frames of memory)
  min_weight: 2                  # a zero crossing needs both samples observed this much
  min_incidence: 0.3             # fuse only pixels whose normal faces the camera this much
  max_rays: 60000                # rays per view; more are counted in report.json detail.rays_dropped
  splat_px: 1                    # z-buffer footprint of a coarse vertex for d̄ (3×3)
  normal_exponent: 8             # superimposing: the atlas' frontal weight (n·v)^k
  min_normal_dot: 0.5            # views more oblique than 60° give nothing
  visibility_m: 0.010            # |z_vertex − d̄| within this: the view sees the vertex
  max_offset_m: 0.010            # larger offsets are ignored (§13: < ~1 cm)
  edge_radius_px: 2              # a coarse depth step within this radius …
  edge_step_m: 0.02              # … larger than this marks a silhouette or occlusion edge
