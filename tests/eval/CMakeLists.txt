holocap_add_test(eval eval_command_test.cc DEPS holocap::capture nlohmann_json::nlohmann_json)
add_dependencies(eval_test holocap)
