# solver_test: solver kernels against plain C++/Eigen references in tests/reference/.
set(SOLVER_RIGID_TESTS
  align_rigid_test.cc ../reference/align_rigid_reference.cc)
set(SOLVER_GRAPH_TESTS
  build_graph_test.cc heat_skinning_test.cc warp_mesh_test.cc)
set(SOLVER_NONRIGID_TESTS
  non_rigid_problem_test.cc align_non_rigid_test.cc real_data_alignment_test.cc)
set(SOLVER_MATCHING_TESTS
  matching_test.cc)
set(SOLVER_NONRIGID_SOLVER_TESTS
  non_rigid_solver_test.cc)
# Learned spectral-embedding correspondences (issue #11).
set(SOLVER_LEARNED_TESTS
  spectral_embedding_test.cc learned_correspondence_test.cc)
holocap_add_test(solver ${SOLVER_RIGID_TESTS} ${SOLVER_GRAPH_TESTS} ${SOLVER_NONRIGID_TESTS} ${SOLVER_NONRIGID_SOLVER_TESTS} ${SOLVER_MATCHING_TESTS} ${SOLVER_LEARNED_TESTS} DEPS holocap::solver opencv_core opencv_imgcodecs
  HEAVY LearnedDeviceTest.KernelsMatchTheHostDescriptorAndModel LearnedSourceTest.BeatsClosestPointAfterARigidMove
        LearnedModelFileTest.RoundTripIsExact)
