holocap_add_test(simulator
  rasterizer_test.cc sensor_model_test.cc subject_test.cc studio_simulator_test.cc surface_visibility_test.cc
  DEPS holocap::capture holocap::calib)
