# Calibration (issue #10): target detection, intrinsics and stereo on real and synthetic views.
set(CALIB_CALIBRATION_TESTS
  board_spec_test.cc
  intrinsics_calibration_test.cc
  stereo_calibration_test.cc
  rig_calibration_test.cc
  calibration_export_test.cc)
holocap_add_test(calib rig_io_test.cc ${CALIB_CALIBRATION_TESTS}
  DEPS holocap::calib opencv_core opencv_calib3d opencv_imgproc opencv_imgcodecs opencv_aruco)

# `holocap calibrate` end to end: its own binary, so calib_test does not wait for the whole server.
# The rig tests render a ChArUco take with the studio simulator (capture/simulator/board_subject.h).
add_executable(calib_cli_test calibrate_command_test.cc)
target_link_libraries(calib_cli_test PRIVATE holocap_test_support holocap::calib holocap::capture opencv_core opencv_aruco
                      nlohmann_json::nlohmann_json GTest::gtest GTest::gmock GTest::gtest_main)
set_target_properties(calib_cli_test PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
add_dependencies(calib_cli_test holocap)
# The rig solve end to end is `heavy` (holocap_add_test): the asan-ubsan preset leaves it out.
gtest_discover_tests(calib_cli_test WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} DISCOVERY_TIMEOUT 60
  TEST_FILTER "-CalibrateCommandTest.RigRecoversSimulatedBarsAndDepthScale")
gtest_discover_tests(calib_cli_test WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} DISCOVERY_TIMEOUT 60
  TEST_FILTER "CalibrateCommandTest.RigRecoversSimulatedBarsAndDepthScale" PROPERTIES LABELS heavy)
