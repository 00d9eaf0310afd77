# holocap::solver: correspondences, rigid and non-rigid alignment. Links holocap::fusion.
set(SOLVER_RIGID_SOURCES
  align_rigid.cc)
set(SOLVER_RIGID_KERNELS
  kernels/align_rigid.cl)
# ED graph sampling, skinning (Euclidean + heat diffusion) and the device mesh warp (§3, §4, §9).
set(SOLVER_GRAPH_SOURCES
  build_graph.cc)
set(SOLVER_GRAPH_KERNELS)
find_package(nanoflann REQUIRED)
set(SOLVER_GRAPH_DEPS nanoflann::nanoflann)
holocap_add_module(solver
  SOURCES ${SOLVER_RIGID_SOURCES} ${SOLVER_GRAPH_SOURCES}
  KERNELS ${SOLVER_RIGID_KERNELS} ${SOLVER_GRAPH_KERNELS}
  KERNEL_HEADERS core/cl/kernels/common.clh core/cl/kernels/camera.clh fusion/kernels/tsdf_common.clh
  DEPS holocap::fusion holocap::core_cl
  PRIVATE_DEPS ${SOLVER_GRAPH_DEPS})
