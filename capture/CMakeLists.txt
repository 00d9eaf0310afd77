# holocap::capture: frames, sequences (format v1), importers and the studio simulator.
# Links holocap::calib and holocap::core only (no OpenCL).
set(CAPTURE_SEQUENCE_SOURCES
  image_io.cc
  sequence_reader.cc
  sequence_writer.cc
  import/import_common.cc
  import/tum_importer.cc
  import/seven_scenes_importer.cc)
set(CAPTURE_SIMULATOR_SOURCES
  )
holocap_add_module(capture
  SOURCES ${CAPTURE_SEQUENCE_SOURCES} ${CAPTURE_SIMULATOR_SOURCES}
  DEPS holocap::calib holocap::core
  PRIVATE_DEPS opencv_core opencv_imgcodecs opencv_imgproc yaml-cpp Threads::Threads)
