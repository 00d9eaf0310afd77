holocap_add_test(cli cli_test.cc align_command_test.cc merge_command_test.cc train_command_test.cc DEPS nlohmann_json::nlohmann_json)
add_dependencies(cli_test holocap)
