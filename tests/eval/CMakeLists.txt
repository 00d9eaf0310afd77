holocap_add_test(eval eval_command_test.cc DEPS holocap::capture nlohmann_json::nlohmann_json)
add_dependencies(eval_test holocap)
# The exact binary this build produced (independent of HOLOCAP_BINARY_DIR).
target_compile_definitions(eval_test PRIVATE HOLOCAP_EXECUTABLE="$<TARGET_FILE:holocap>")
