# holocap::atlas: mesh simplification (OpenMesh), the per-triangle texture atlas (OpenCL) and the
# textured writers (Draco GLB, OBJ + MTL + PNG). Links holocap::fusion (the frame's device views).
# TinyGLTF is listed before draco on purpose: libdraco.so exports its bundled tinygltf, and whichever
# comes first on the link line serves the simulator's glTF loading (README.md).
find_package(draco REQUIRED)
find_package(OpenMesh REQUIRED)
find_package(TinyGLTF REQUIRED)
set(ATLAS_BAKE_SOURCES
  atlas_layout.cc atlas_views.cc atlas_baker.cc photometric_refine.cc)
set(ATLAS_BAKE_KERNELS
  kernels/bake_atlas.cl kernels/photometric_refine.cl)
set(ATLAS_WRITER_SOURCES
  glb_writer.cc obj_writer.cc obj_reader.cc simplify_mesh.cc mesh_renderer.cc)
holocap_add_module(atlas
  SOURCES ${ATLAS_BAKE_SOURCES} ${ATLAS_WRITER_SOURCES}
  KERNELS ${ATLAS_BAKE_KERNELS}
  KERNEL_HEADERS core/cl/kernels/common.clh core/cl/kernels/camera.clh atlas/kernels/atlas_view.clh
  DEPS holocap::fusion holocap::core
  PRIVATE_DEPS TinyGLTF::TinyGLTF draco::draco OpenMeshCore OpenMeshTools opencv_core opencv_imgcodecs opencv_imgproc fmt::fmt)
# libdraco.so exports the tinygltf it bundles (117 symbols, `nm -D`). With Debian's default
# --as-needed, a link line with libtinygltf before libdraco still records libdraco first when no
# tinygltf symbol is undefined yet at that point, and the simulator's glTF loader then runs
# draco's copy ("one or more FS callback not set"). No --as-needed for consumers keeps the
# link-line order, and TinyGLTF comes first above.
target_link_options(holocap_atlas INTERFACE "LINKER:--no-as-needed")
