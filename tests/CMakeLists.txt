# Test support: status assertions, paths, tolerances and the plain C++/Eigen references.
add_library(holocap_test_support STATIC support/test_env.cc reference/depth_to_vertex.cc)
target_include_directories(holocap_test_support PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/tests)
target_link_libraries(holocap_test_support PUBLIC holocap::core GTest::gtest GTest::gmock)
target_compile_definitions(holocap_test_support PRIVATE HOLOCAP_TEST_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                                        HOLOCAP_TEST_BINARY_DIR="${CMAKE_BINARY_DIR}")

# One test binary per module; each folder's CMakeLists.txt lists its sources.
add_subdirectory(core)
add_subdirectory(core_cl)
foreach(dir calib capture simulator eval fusion solver atlas server)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
add_subdirectory(cli)

if(HOLOCAP_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(benchmarks)
endif()
