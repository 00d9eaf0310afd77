# atlas_test (TinyGLTF before draco: libdraco exports its own tinygltf, atlas/README.md): the layout, bake_atlas.cl against tests/reference/atlas_reference.*, the writers.
set(ATLAS_BAKE_TESTS
  atlas_test.cc ../reference/atlas_reference.cc)
set(ATLAS_WRITER_TESTS
  writers_test.cc)
find_package(draco REQUIRED)
find_package(TinyGLTF REQUIRED)
holocap_add_test(atlas ${ATLAS_BAKE_TESTS} ${ATLAS_WRITER_TESTS}
  DEPS holocap::atlas TinyGLTF::TinyGLTF draco::draco opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json)
