holocap_add_test(calib rig_io_test.cc DEPS holocap::calib opencv_core opencv_calib3d)
