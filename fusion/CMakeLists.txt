holocap_add_module(fusion DEPS holocap::core)
