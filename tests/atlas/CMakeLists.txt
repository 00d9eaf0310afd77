# atlas_test (TinyGLTF before draco: libdraco exports its own tinygltf, atlas/README.md): the layout, bake_atlas.cl and photometric_refine.cl against tests/reference/atlas_reference.*, the writers.
set(ATLAS_BAKE_TESTS
  atlas_test.cc ../reference/atlas_reference.cc)
set(ATLAS_WRITER_TESTS
  writers_test.cc)
find_package(draco REQUIRED)
find_package(TinyGLTF REQUIRED)
holocap_add_test(atlas ${ATLAS_BAKE_TESTS} ${ATLAS_WRITER_TESTS}
  DEPS holocap::atlas TinyGLTF::TinyGLTF draco::draco opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json)
add_dependencies(atlas_test holocap)

# GLB validity (issue #7): the Khronos validator (npm gltf-validator in web/node_modules) and
# Debian's draco_decoder on real `holocap reconstruct --format glb` output.
find_program(HOLOCAP_NODE node)
if(HOLOCAP_NODE)
  add_test(NAME atlas.glb_validity
           COMMAND ${HOLOCAP_NODE} ${CMAKE_SOURCE_DIR}/tests/atlas/glb_validity_test.mjs $<TARGET_FILE:holocap>
           WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
else()
  add_test(NAME atlas.glb_validity
           COMMAND sh -c "echo 'node not found: run scripts/install-deps.sh (installs nodejs and npm)' >&2; exit 1")
endif()
set_tests_properties(atlas.glb_validity PROPERTIES TIMEOUT 600 LABELS heavy)  # holocap_add_test HEAVY
