holocap_add_module(capture DEPS holocap::core)
