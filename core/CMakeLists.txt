# holocap::core: status, logging, config, camera model and maths. No OpenCL.
holocap_add_module(core
  SOURCES status.cc check.cc log.cc config.cc se3.cc camera_model.cc ply_io.cc
          mesh_sampling.cc mesh_subdivide.cc mesh_distance.cc surface_metrics.cc winding_number.cc part_metrics.cc trajectory.cc mesh_manifest.cc progress.cc file_io.cc option_check.cc
  DEPS Eigen3::Eigen fmt::fmt spdlog::spdlog
  PRIVATE_DEPS yaml-cpp nlohmann_json::nlohmann_json)

# holocap::core_cl: the OpenCL runtime, kernel registry and shared device headers.
holocap_add_module(core_cl
  SOURCES cl/cl_status.cc cl/context.cc cl/program_registry.cc cl/depth_to_vertex.cc
  KERNELS kernels/depth_to_vertex.cl
  KERNEL_HEADERS core/cl/kernels/common.clh core/cl/kernels/camera.clh
  DEPS holocap::core OpenCL::OpenCL OpenCL::HeadersCpp)
# The generated header lives at gen/core_cl/core_cl_kernels.h → holocap::core_cl::EmbeddedKernels().
