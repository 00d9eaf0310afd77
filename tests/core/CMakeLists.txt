holocap_add_test(core
  status_test.cc config_test.cc camera_model_test.cc se3_test.cc log_test.cc
  ply_io_test.cc
  DEPS opencv_core opencv_calib3d nlohmann_json::nlohmann_json)
