# holocap::solver: correspondences, rigid and non-rigid alignment. Links holocap::fusion.
set(SOLVER_RIGID_SOURCES
  align_rigid.cc)
set(SOLVER_RIGID_KERNELS
  kernels/align_rigid.cl)
holocap_add_module(solver
  SOURCES ${SOLVER_RIGID_SOURCES}
  KERNELS ${SOLVER_RIGID_KERNELS}
  KERNEL_HEADERS core/cl/kernels/common.clh core/cl/kernels/camera.clh fusion/kernels/tsdf_common.clh
  DEPS holocap::fusion holocap::core_cl)
