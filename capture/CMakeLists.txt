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
  simulator/board_subject.cc
  simulator/gltf_subject.cc
  simulator/md2_subject.cc
  simulator/mesh_subject.cc
  simulator/rasterizer.cc
  simulator/sensor_model.cc
  simulator/simulate_sequence.cc
  simulator/studio8_rig.cc
  simulator/studio_simulator.cc
  simulator/subject.cc
  simulator/surface_visibility.cc)
# Live capture (issue #9): sensor sources by URI (replay:, sim:, aravis:, usb:), the frame
# synchroniser and the crash-safe recorder.
set(CAPTURE_LIVE_SOURCES
  source/source_uri.cc
  source/capture_rig.cc
  source/replay_source.cc
  source/sim_source.cc
  source/source_factory.cc
  sync/frame_synchronizer.cc
  sync/capture_session.cc
  record/recorder.cc
  record/sequence_index.cc)
find_package(TinyGLTF REQUIRED)  # Debian's shared libtinygltf (README.Debian); simulator glTF loading
holocap_add_module(capture
  SOURCES ${CAPTURE_SEQUENCE_SOURCES} ${CAPTURE_SIMULATOR_SOURCES} ${CAPTURE_LIVE_SOURCES}
  DEPS holocap::calib holocap::core
  PRIVATE_DEPS opencv_core opencv_imgcodecs opencv_imgproc yaml-cpp Threads::Threads TinyGLTF::TinyGLTF spdlog::spdlog fmt::fmt)
# Camera sources of the live capture (issue #9), each built when pkg-config finds its library:
# aravis: through Aravis 0.8, usb: through libusb 1.0 (scripts/install-deps.sh installs both).
find_package(PkgConfig REQUIRED)
pkg_check_modules(ARAVIS IMPORTED_TARGET aravis-0.8)
if(ARAVIS_FOUND)
  target_sources(holocap_capture PRIVATE source/aravis_source.cc)
  target_link_libraries(holocap_capture PRIVATE PkgConfig::ARAVIS)
endif()
pkg_check_modules(LIBUSB IMPORTED_TARGET libusb-1.0)
target_sources(holocap_capture PRIVATE source/usb_source.cc  # the protocol; tested with scripted transports
  source/uvc_stream.cc source/uvc_payload_assembler.cc source/uvc_format.cc
  source/uvc_probe_commit.cc source/uvc_clock.cc source/device_listing.cc)
if(LIBUSB_FOUND)
  target_sources(holocap_capture PRIVATE source/libusb_transport.cc)
  target_link_libraries(holocap_capture PRIVATE PkgConfig::LIBUSB)
endif()
set(CAPTURE_DEVICE_DEFINES "")
if(ARAVIS_FOUND)
  list(APPEND CAPTURE_DEVICE_DEFINES HOLOCAP_CAPTURE_ARAVIS)
endif()
if(LIBUSB_FOUND)
  list(APPEND CAPTURE_DEVICE_DEFINES HOLOCAP_CAPTURE_USB)
endif()
set_source_files_properties(source/source_factory.cc source/usb_source.cc source/device_listing.cc PROPERTIES
  COMPILE_DEFINITIONS "${CAPTURE_DEVICE_DEFINES}")
