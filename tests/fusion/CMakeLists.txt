# fusion_test: each kernel against its plain C++/Eigen reference in tests/reference/.
set(FUSION_VIEWS_TESTS
  build_views_test.cc ../reference/build_views_reference.cc)
set(FUSION_VOLUME_TESTS
  tsdf_volume_test.cc integrate_volume_test.cc extract_mesh_test.cc brick_streamer_test.cc
  ../reference/tsdf_reference.cc)
set(FUSION_RAYCAST_TESTS
  raycast_test.cc ../reference/raycast_reference.cc)
set(FUSION_WARP_TESTS
  warp_volume_test.cc ../reference/warp_volume_reference.cc)
set(FUSION_DETAIL_TESTS
  detail_layer_test.cc ../reference/detail_layer_reference.cc)
set(FUSION_ACCURACY_TESTS
  multiview_accuracy_test.cc)
holocap_add_test(fusion ${FUSION_VIEWS_TESTS} ${FUSION_VOLUME_TESTS} ${FUSION_RAYCAST_TESTS} ${FUSION_WARP_TESTS} ${FUSION_DETAIL_TESTS}
  ${FUSION_ACCURACY_TESTS}
  DEPS holocap::fusion
  HEAVY WarpVolumeTest.VolumeWarpMatchesReferenceAndLandsOnTheMovedSphere
        MultiViewAccuracyTest.StridedAllocationKeepsTheSurfaceOfEveryPixelsWalk)  # host code: IntegrateVolumeTest.Strided…
