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
# UVC probe/commit with scripted control transfers, the SCR clock fit, the device listing.
target_sources(capture_test PRIVATE uvc_probe_commit_test.cc uvc_clock_test.cc device_listing_test.cc)
if(ARAVIS_FOUND)
  set_source_files_properties(device_listing_test.cc PROPERTIES COMPILE_DEFINITIONS HOLOCAP_TEST_ARAVIS)
endif()
target_link_libraries(capture_test PRIVATE opencv_imgproc)
# The USB protocol objects and their tests once more with AddressSanitizer (LeakSanitizer on): a
# removal, reset or hotplug must not leak or touch freed transfers. The instrumented objects
# stand in for holocap_capture's own copies, which the linker then never pulls from the archive.
if(LIBUSB_FOUND)
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(LIBUSB_ASAN REQUIRED IMPORTED_TARGET libusb-1.0)  # imported targets are per directory
  set(USB_ASAN_SOURCES
    ${PROJECT_SOURCE_DIR}/capture/source/usb_source.cc
    ${PROJECT_SOURCE_DIR}/capture/source/uvc_stream.cc
    ${PROJECT_SOURCE_DIR}/capture/source/uvc_payload_assembler.cc
    ${PROJECT_SOURCE_DIR}/capture/source/uvc_format.cc
    ${PROJECT_SOURCE_DIR}/capture/source/uvc_probe_commit.cc
    ${PROJECT_SOURCE_DIR}/capture/source/uvc_clock.cc
    ${PROJECT_SOURCE_DIR}/capture/source/libusb_transport.cc)
  add_executable(usb_asan_test usb_source_test.cc uvc_color_test.cc uvc_probe_commit_test.cc uvc_clock_test.cc
                 ${USB_ASAN_SOURCES})
  target_compile_definitions(usb_asan_test PRIVATE HOLOCAP_CAPTURE_USB)
  target_compile_options(usb_asan_test PRIVATE -fsanitize=address -fno-omit-frame-pointer)
  target_link_options(usb_asan_test PRIVATE -fsanitize=address)
  target_link_libraries(usb_asan_test PRIVATE holocap_test_support holocap::capture PkgConfig::LIBUSB_ASAN opencv_core opencv_imgcodecs
                        opencv_imgproc spdlog::spdlog fmt::fmt GTest::gtest GTest::gmock GTest::gtest_main)
  set_target_properties(usb_asan_test PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  gtest_discover_tests(usb_asan_test WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} DISCOVERY_TIMEOUT 60 TEST_PREFIX "asan.")
endif()
