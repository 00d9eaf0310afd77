holocap_add_test(core
  status_test.cc config_test.cc camera_model_test.cc se3_test.cc log_test.cc
  ply_io_test.cc mesh_sampling_test.cc mesh_distance_test.cc surface_metrics_test.cc trajectory_test.cc
  mesh_manifest_test.cc winding_number_test.cc part_metrics_test.cc file_io_test.cc
  DEPS opencv_core opencv_calib3d nlohmann_json::nlohmann_json)
