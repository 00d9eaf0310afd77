holocap_add_module(solver DEPS holocap::core)
