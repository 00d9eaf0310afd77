# holocap::fusion: device views, the sparse TSDF volume, integration, raycasting, meshing.
# Links holocap::core_cl; each .cl file is embedded and has a host twin and an Eigen reference test.
set(FUSION_VIEWS_SOURCES
  device_views.cc build_views.cc)
set(FUSION_VIEWS_KERNELS
  kernels/build_views.cl)
set(FUSION_VOLUME_SOURCES
  tsdf_volume.cc integrate_volume.cc extract_mesh.cc brick_streamer.cc)
set(FUSION_VOLUME_KERNELS
  kernels/tsdf_volume.cl kernels/integrate_volume.cl kernels/marching_cubes.cl)
set(FUSION_WARP_SOURCES
  warp_volume.cc)
set(FUSION_WARP_KERNELS
  kernels/warp_volume.cl)
set(FUSION_RAYCAST_SOURCES
  raycast.cc)
set(FUSION_RAYCAST_KERNELS
  kernels/raycast.cl)
set(FUSION_DETAIL_SOURCES
  detail_layer.cc)
set(FUSION_DETAIL_KERNELS
  kernels/detail_layer.cl)
holocap_add_module(fusion
  SOURCES ${FUSION_VIEWS_SOURCES} ${FUSION_VOLUME_SOURCES} ${FUSION_RAYCAST_SOURCES} ${FUSION_WARP_SOURCES}
          ${FUSION_DETAIL_SOURCES}
  KERNELS ${FUSION_VIEWS_KERNELS} ${FUSION_VOLUME_KERNELS} ${FUSION_RAYCAST_KERNELS} ${FUSION_WARP_KERNELS}
          ${FUSION_DETAIL_KERNELS}
  KERNEL_HEADERS core/cl/kernels/common.clh core/cl/kernels/camera.clh fusion/kernels/tsdf_common.clh
  DEPS holocap::capture holocap::calib holocap::core_cl)
