# holocap::solver: correspondences, rigid and non-rigid alignment. Links holocap::fusion.
set(SOLVER_RIGID_SOURCES
  align_rigid.cc)
set(SOLVER_RIGID_KERNELS
  kernels/align_rigid.cl)
# ED graph sampling, skinning (Euclidean + heat diffusion) and the device mesh warp (§3, §4, §9).
set(SOLVER_GRAPH_SOURCES
  build_graph.cc heat_skinning.cc device_graph.cc device_warp_field.cc warp_mesh.cc)
set(SOLVER_GRAPH_KERNELS
  kernels/warp_mesh.cl)
find_package(nanoflann REQUIRED)
find_package(OpenMesh REQUIRED)
# heat_skinning.cc also uses CHOLMOD, found and linked by the non-rigid block below.
set(SOLVER_GRAPH_DEPS nanoflann::nanoflann OpenMeshCore)
# Non-rigid LM solve of the ED graph (§4–§6): host energy + CHOLMOD backend, device assembly + PCG.
set(SOLVER_NONRIGID_SOURCES
  align_non_rigid.cc block_sparse_structure.cc non_rigid_device.cc non_rigid_problem.cc sparse_cholesky.cc)
set(SOLVER_NONRIGID_KERNELS
  kernels/non_rigid_device.cl)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)  # SuiteSparse 5.12 ships no CMake config
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
# Forward/backward/final matching around the non-rigid solve (§7), the correspondence sources and
# the data cloud; TrackNonRigid.
set(SOLVER_MATCHING_SOURCES
  correspondence_source.cc data_cloud.cc non_rigid_matching.cc point_index.cc)
# Persistent non-rigid solver (once per key mesh/graph, reused per frame) and fixed-data solves.
set(SOLVER_NONRIGID_SOLVER_SOURCES
  non_rigid_solver.cc)
# Learned spectral-embedding correspondences (§2.5, issue #11): Laplacian eigenmaps (targets),
# local descriptors, the embedding model (configs/models/corr.bin) and the "learned" source.
set(SOLVER_LEARNED_SOURCES
  learned_point_grid.cc learned_features.cc learned_embedding_model.cc learned_correspondence_source.cc
  learned_embedding_device.cc spectral_embedding.cc)
set(SOLVER_LEARNED_KERNELS
  kernels/learned_embedding.cl)
# The default model path resolves in the source tree when run from elsewhere.
set_source_files_properties(learned_correspondence_source.cc PROPERTIES COMPILE_DEFINITIONS "HOLOCAP_SOURCE_DIR=\"${CMAKE_SOURCE_DIR}\"")
holocap_add_module(solver
  SOURCES ${SOLVER_RIGID_SOURCES} ${SOLVER_GRAPH_SOURCES} ${SOLVER_NONRIGID_SOURCES} ${SOLVER_NONRIGID_SOLVER_SOURCES} ${SOLVER_MATCHING_SOURCES} ${SOLVER_LEARNED_SOURCES}
  KERNELS ${SOLVER_RIGID_KERNELS} ${SOLVER_GRAPH_KERNELS} ${SOLVER_NONRIGID_KERNELS} ${SOLVER_LEARNED_KERNELS}
  KERNEL_HEADERS core/cl/kernels/common.clh core/cl/kernels/camera.clh fusion/kernels/tsdf_common.clh
  DEPS holocap::fusion holocap::core_cl
  PRIVATE_DEPS ${SOLVER_GRAPH_DEPS} ${CHOLMOD_LIBRARY})
target_include_directories(holocap_solver PRIVATE ${CHOLMOD_INCLUDE_DIR})
