holocap_add_test(server scan_test.cc DEPS holocap::server nlohmann_json::nlohmann_json)
add_dependencies(server_test holocap)
