holocap_add_module(calib DEPS holocap::core)
