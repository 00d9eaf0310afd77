cmake_minimum_required(VERSION 3.25)
project(holocap VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

option(HOLOCAP_BUILD_TESTS "Build the ctest suite" ON)
option(HOLOCAP_BUILD_BENCHMARKS "Build the Google Benchmark binaries" ON)

add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers)

# Debug info is zlib-compressed in objects and binaries (gdb, addr2line and the sanitizers read it).
# Uncompressed, the release and ASan trees of one CI run took 10.3 GB and filled a CI disk.
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-gz HOLOCAP_HAVE_GZ)
if(HOLOCAP_HAVE_GZ)
  add_compile_options(-gz)
  add_link_options(-gz)
endif()

# Third-party packages, all from Debian 12 (scripts/install-deps.sh).
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)
# OpenCL: the C headers must be found before the C++ headers (libraries.md §2.1).
find_package(OpenCLHeaders REQUIRED)
find_package(OpenCLHeadersCpp REQUIRED)
find_package(OpenCL REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)

include(cmake/HolocapModule.cmake)

set(HOLOCAP_VERSION_STRING ${PROJECT_VERSION})

add_subdirectory(core)
add_subdirectory(calib)
add_subdirectory(capture)
add_subdirectory(fusion)
add_subdirectory(solver)
add_subdirectory(atlas)
add_subdirectory(server)

if(HOLOCAP_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  add_subdirectory(tests)
endif()
