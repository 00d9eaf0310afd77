# holocap::calib: the rig model and its file formats (links holocap::core only, no OpenCL), and
# the calibration of it from target views (OpenCV calib3d/aruco, private to this module).
set(CALIB_SOURCES
  rig.cc
  rig_io.cc)
# Calibration: target detection, intrinsics, stereo/rig extrinsics (issue #10).
set(CALIB_CALIBRATION_SOURCES
  board_spec.cc
  board_detection.cc
  intrinsics_calibration.cc
  stereo_calibration.cc
  rig_calibration.cc
  calibration_export.cc)
find_package(Ceres REQUIRED)
set(CALIB_CALIBRATION_DEPS opencv_core opencv_imgproc opencv_imgcodecs opencv_calib3d opencv_aruco Ceres::ceres)
holocap_add_module(calib
  SOURCES ${CALIB_SOURCES} ${CALIB_CALIBRATION_SOURCES}
  DEPS holocap::core
  PRIVATE_DEPS yaml-cpp ${CALIB_CALIBRATION_DEPS})
