# holocap_add_module(<name>
#   SOURCES <.cc ...>
#   [KERNELS <.cl ...>]          OpenCL programs, one per host .cc, embedded at build time
#   [KERNEL_HEADERS <.clh ...>]  shared device code, prepended in this order to every program
#   [DEPS <targets ...>]         public link dependencies
#   [PRIVATE_DEPS <targets ...>])
# Builds the static library holocap_<name>, aliased holocap::<name>. With KERNELS it also
# generates <name>/<name>_kernels.{h,cc} declaring holocap::<name>::EmbeddedKernels().
function(holocap_add_module name)
  cmake_parse_arguments(ARG "" "" "SOURCES;KERNELS;KERNEL_HEADERS;DEPS;PRIVATE_DEPS" ${ARGN})
  set(sources ${ARG_SOURCES})
  if(ARG_KERNELS)
    set(gen_dir ${CMAKE_BINARY_DIR}/gen/${name})
    set(out_cc ${gen_dir}/${name}_kernels.cc)
    set(out_h ${gen_dir}/${name}_kernels.h)
    set(kernel_paths "")
    foreach(k ${ARG_KERNELS})
      get_filename_component(abs ${k} ABSOLUTE)
      list(APPEND kernel_paths ${abs})
    endforeach()
    set(header_paths "")
    foreach(h ${ARG_KERNEL_HEADERS})
      get_filename_component(abs ${h} ABSOLUTE BASE_DIR ${CMAKE_SOURCE_DIR})
      list(APPEND header_paths ${abs})
    endforeach()
    string(REPLACE ";" "|" kernel_arg "${kernel_paths}")
    string(REPLACE ";" "|" header_arg "${header_paths}")
    add_custom_command(
      OUTPUT ${out_cc} ${out_h}
      COMMAND ${CMAKE_COMMAND} -DMODULE=${name} -DSOURCE_ROOT=${CMAKE_SOURCE_DIR}
              "-DKERNELS=${kernel_arg}" "-DHEADERS=${header_arg}"
              -DOUT_CC=${out_cc} -DOUT_H=${out_h}
              -P ${CMAKE_SOURCE_DIR}/cmake/EmbedKernels.cmake
      DEPENDS ${kernel_paths} ${header_paths} ${CMAKE_SOURCE_DIR}/cmake/EmbedKernels.cmake
      COMMENT "Embedding OpenCL kernels of ${name}"
      VERBATIM)
    list(APPEND sources ${out_cc})
  endif()
  if(NOT sources)
    # A module whose stages are not written yet: an interface target so the dependency graph
    # (and its README) exists from the start.
    add_library(holocap_${name} INTERFACE)
    add_library(holocap::${name} ALIAS holocap_${name})
    target_include_directories(holocap_${name} INTERFACE $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}>)
    target_link_libraries(holocap_${name} INTERFACE ${ARG_DEPS})
    return()
  endif()
  add_library(holocap_${name} STATIC ${sources})
  add_library(holocap::${name} ALIAS holocap_${name})
  target_include_directories(holocap_${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}> $<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/gen>)
  target_link_libraries(holocap_${name} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
endfunction()

# holocap_add_test(<module> <sources ...> [DEPS <targets ...>] [SERIAL <gtest patterns ...>]
#                  [HEAVY <gtest patterns ...>])
# One gtest binary per module, tests discovered individually. SERIAL names the tests that measure
# the wall clock (real-time pacing, detection latencies): ctest runs them with RUN_SERIAL, so a
# latency bound measures holocap and not the test that happens to run beside it on two cores.
# HEAVY names the long end-to-end tests (minutes under AddressSanitizer) whose host code smaller
# tests also cover: they get the ctest label `heavy`, which the asan-ubsan test preset leaves out
# (CMakePresets.json). The release `make test` runs them all.
function(holocap_add_test module)
  cmake_parse_arguments(ARG "" "" "DEPS;SERIAL;HEAVY" ${ARGN})
  set(target ${module}_test)
  if(NOT ARG_UNPARSED_ARGUMENTS)
    return()  # a module whose tests are not written yet
  endif()
  add_executable(${target} ${ARG_UNPARSED_ARGUMENTS})
  target_link_libraries(${target} PRIVATE holocap_test_support ${ARG_DEPS} GTest::gtest GTest::gmock
                        GTest::gtest_main)
  set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  list(JOIN ARG_SERIAL ":" serial_filter)
  list(JOIN ARG_HEAVY ":" heavy_filter)
  set(others ${ARG_SERIAL} ${ARG_HEAVY})
  list(JOIN others ":" others_filter)
  if(others_filter)
    gtest_discover_tests(${target}
      WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
      DISCOVERY_TIMEOUT 60
      TEST_FILTER "-${others_filter}")
  else()
    gtest_discover_tests(${target}
      WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
      DISCOVERY_TIMEOUT 60)
  endif()
  if(serial_filter)
    gtest_discover_tests(${target}
      WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
      DISCOVERY_TIMEOUT 60
      TEST_FILTER "${serial_filter}"
      PROPERTIES RUN_SERIAL TRUE)
  endif()
  if(heavy_filter)
    gtest_discover_tests(${target}
      WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
      DISCOVERY_TIMEOUT 60
      TEST_FILTER "${heavy_filter}"
      PROPERTIES LABELS heavy)
  endif()
endfunction()
