# Test support: matchers, tolerances and plain C++/Eigen reference implementations.
add_library(holocap_test_support STATIC support/test_env.cc reference/depth_to_vertex.cc)
target_include_directories(holocap_test_support PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/tests)
target_link_libraries(holocap_test_support PUBLIC holocap::core GTest::gtest GTest::gmock)

holocap_add_test(core core/status_test.cc core/config_test.cc core/camera_model_test.cc core/se3_test.cc
                 core/log_test.cc DEPS opencv_core opencv_calib3d nlohmann_json::nlohmann_json)
holocap_add_test(core_cl core_cl/program_registry_test.cc core_cl/depth_to_vertex_test.cc
                 DEPS holocap::core_cl opencv_imgcodecs)
holocap_add_test(cli cli/cli_test.cc DEPS nlohmann_json::nlohmann_json)
add_dependencies(cli_test holocap)

if(HOLOCAP_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(benchmarks)
endif()
