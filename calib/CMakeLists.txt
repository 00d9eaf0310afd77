# holocap::calib: the rig model and its file formats. Links holocap::core only (no OpenCL).
set(CALIB_SOURCES
  rig.cc
  rig_io.cc)
holocap_add_module(calib
  SOURCES ${CALIB_SOURCES}
  DEPS holocap::core
  PRIVATE_DEPS yaml-cpp)
