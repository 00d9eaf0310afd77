holocap_add_test(capture
  image_io_test.cc sequence_test.cc import_test.cc sequence_cli_test.cc
  source_test.cc frame_synchronizer_test.cc recorder_test.cc capture_cli_test.cc
  usb_source_test.cc capture_session_test.cc
  DEPS holocap::capture opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json
  SERIAL CaptureSessionTest.* AravisSourceTest.* ReplaySourceTest.Realtime* RecorderTest.DiskFull*)
add_dependencies(capture_test holocap)
# Fake GigE cameras (Aravis' arv-fake-gv-camera-0.8) in a private network namespace.
if(ARAVIS_FOUND)
  target_sources(capture_test PRIVATE aravis_source_test.cc)
endif()
# USB colour (YUYV, MJPEG) through scripted transports (scripted_usb_transport.h).
target_sources(capture_test PRIVATE uvc_color_test.cc)
target_link_libraries(capture_test PRIVATE opencv_imgproc)
