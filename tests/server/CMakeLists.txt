# Gateway (issue #8): the HCM1 header, the Draco round trip, and the Beast server against a Beast
# client in the test.
set(SERVER_GATEWAY_TEST_SOURCES stream_header_test.cc draco_mesh_codec_test.cc stream_server_test.cc
  serve_command_test.cc)
# Processes (issue #8): the shared-memory ring, the supervisor (kill -9 trials, sd_notify).
set(SERVER_PROCESS_TEST_SOURCES shm_ring_test.cc supervisor_test.cc)
# Live capture under the supervisor (issues #8, #9): frame set and capture stats messages, the
# capture metrics, the capture-worker child (wall-clock: replay pacing, kill -9, so SERIAL).
set(SERVER_LIVE_CAPTURE_TEST_SOURCES capture_worker_test.cc)
# Shared by the process tests: holocap as a child process, HTTP GET, a timed /stream client.
set(SERVER_TEST_SUPPORT_SOURCES server_test_support.cc)
find_package(TinyGLTF REQUIRED)
holocap_add_test(server scan_test.cc reconstruct_test.cc ${SERVER_GATEWAY_TEST_SOURCES} ${SERVER_PROCESS_TEST_SOURCES} ${SERVER_LIVE_CAPTURE_TEST_SOURCES} ${SERVER_TEST_SUPPORT_SOURCES} DEPS holocap::server nlohmann_json::nlohmann_json TinyGLTF::TinyGLTF
  SERIAL StreamServerTest.ConnectionLimit* StreamServerTest.IdleClient* StreamServerTest.StalledClient*
         StreamServerTest.ClientThatStopsReading* StreamServerTest.StopCloses*
         ShmRingTest.WaitForNewer* SupervisorTest.SendsReady* SupervisorTest.ServeWithConfig*
         SupervisorTest.KillNine* SupervisorTest.HungChild* CaptureWorkerTest.*
  HEAVY ReconstructTest.TexturedOutputBeatsVertexColourOnHeldOutViews ReconstructTest.ReconstructsASimulatedTakeAccurately
        ReconstructTest.EvalReportsBridgedPartsOfAContactTake
        ScanTest.RecoversTrajectoryAndSurfaceOfARigidlyMovedSubject
        SupervisorTest.ReconstructWorkerStreamsPipelineMeshesOfASequence)
add_dependencies(server_test holocap)
# Textured live stream (issue #8): the tests decode the atlas JPEG with cv::imdecode.
target_link_libraries(server_test PRIVATE opencv_core opencv_imgcodecs)

# The Node client test (ws + draco3d from web/node_modules, scripts/install-web-deps.sh): starts
# `holocap serve` on a manifest it writes, decodes every frame, checks ids and vertex counts.
find_program(HOLOCAP_NODE node)
if(HOLOCAP_NODE)
  add_test(NAME gateway.node_client
           COMMAND ${HOLOCAP_NODE} ${CMAKE_SOURCE_DIR}/tests/server/node_client_test.mjs $<TARGET_FILE:holocap>
           WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
else()
  # Fails (never skips): the test needs node.
  add_test(NAME gateway.node_client
           COMMAND sh -c "echo 'node not found: run scripts/install-deps.sh (installs nodejs and npm)' >&2; exit 1")
endif()
set_tests_properties(gateway.node_client PROPERTIES TIMEOUT 60)

# The viewer end to end in Debian's headless Chromium (playwright-core from web/node_modules):
# >= 30 frames decoded by DRACOLoader, increasing ids, the subject in the centre of the canvas.
if(HOLOCAP_NODE)
  add_test(NAME gateway.browser_viewer
           COMMAND ${HOLOCAP_NODE} ${CMAKE_SOURCE_DIR}/tests/server/browser_viewer_test.mjs $<TARGET_FILE:holocap>
           WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
else()
  add_test(NAME gateway.browser_viewer
           COMMAND sh -c "echo 'node not found: run scripts/install-deps.sh (installs nodejs and npm)' >&2; exit 1")
endif()
set_tests_properties(gateway.browser_viewer PROPERTIES TIMEOUT 90)

# The systemd unit (issue #8): systemd-analyze verify on a copy whose ExecStart is this build's holocap.
add_test(NAME server.systemd_unit_verify
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/systemd_unit_test.sh ${CMAKE_SOURCE_DIR}/configs/systemd/holocap.service
                 $<TARGET_FILE:holocap> ${CMAKE_CURRENT_BINARY_DIR}/systemd_unit)
set_tests_properties(server.systemd_unit_verify PROPERTIES TIMEOUT 60)
