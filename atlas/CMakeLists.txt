holocap_add_module(atlas DEPS holocap::core)
