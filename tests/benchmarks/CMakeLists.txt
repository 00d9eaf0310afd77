# Google Benchmark binaries: built with the tree, never run by ctest. See docs/benchmarks.md.
add_executable(core_cl_benchmark core_cl_benchmark.cc)
target_link_libraries(core_cl_benchmark PRIVATE holocap::core_cl benchmark::benchmark)
set_target_properties(core_cl_benchmark PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
add_executable(simulator_benchmark simulator_benchmark.cc)
target_link_libraries(simulator_benchmark PRIVATE holocap::capture benchmark::benchmark)
set_target_properties(simulator_benchmark PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
