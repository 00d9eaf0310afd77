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
# The rig solves end to end (simulate a ChArUco take, then `holocap calibrate rig`) are `heavy`
# (holocap_add_test): the asan-ubsan preset leaves them out. Their host code runs under ASan in
# the smaller tests of calib_test (RigCalibrationTest.*: poses, depth scale, depth-to-colour from
# exact board planes) and BoardSubjectTest.TextureMatchesTheBoardFrame. Under ASan they took 284 s
# (depth-to-colour) and 71 s (simulate board take); the rig solve was left out before.
set(CALIB_CLI_HEAVY "CalibrateCommandTest.RigRecoversSimulatedBarsAndDepthScale:CalibrateCommandTest.RigFitsDepthToColourFromTheBoardPlane:BoardSubjectTest.SimulateWritesABoardTakeThatCalibrates")
gtest_discover_tests(calib_cli_test WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} DISCOVERY_TIMEOUT 60
  TEST_FILTER "-${CALIB_CLI_HEAVY}")
gtest_discover_tests(calib_cli_test WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} DISCOVERY_TIMEOUT 60
  TEST_FILTER "${CALIB_CLI_HEAVY}" PROPERTIES LABELS heavy)
