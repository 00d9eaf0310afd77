# Calibration (issue #10): target detection, intrinsics and stereo on real and synthetic views.
set(CALIB_CALIBRATION_TESTS
  board_spec_test.cc
  intrinsics_calibration_test.cc
  stereo_calibration_test.cc)
holocap_add_test(calib rig_io_test.cc ${CALIB_CALIBRATION_TESTS}
  DEPS holocap::calib opencv_core opencv_calib3d opencv_imgproc opencv_imgcodecs opencv_aruco)
