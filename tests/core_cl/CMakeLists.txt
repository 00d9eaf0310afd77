holocap_add_test(core_cl program_registry_test.cc depth_to_vertex_test.cc
  DEPS holocap::core_cl opencv_imgcodecs)
