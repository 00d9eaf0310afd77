configure_file(version.h.in ${CMAKE_BINARY_DIR}/gen/server/version.h @ONLY)

# holocap::server: wiring only — the CLI subcommands, later the Pipeline, processes and gateway.
set(SERVER_CLI_SOURCES
  cli/command.cc
  cli/devices_command.cc
  cli/eval_command.cc
  cli/sequence_command.cc
  cli/simulate_command.cc
  cli/scan_command.cc
  cli/align_command.cc
  cli/reconstruct_command.cc
  pipeline.cc
  pipeline_reconstruct.cc
  output_stage.cc
  cli/export_command.cc
  cli/merge_command.cc)
# The gateway (issue #8): Draco mesh stream over WebSocket (Boost.Beast, header-only), the HCM1
# header, /status and /metrics (prometheus-cpp core), and `holocap serve`.
find_package(draco REQUIRED)
find_package(Boost 1.74 REQUIRED)
find_package(prometheus-cpp REQUIRED)
set(SERVER_GATEWAY_SOURCES
  gateway/stream_header.cc
  gateway/draco_mesh_codec.cc
  gateway/gateway_metrics.cc
  gateway/stream_server.cc
  gateway/web_root.cc
  cli/serve_command.cc)
set(SERVER_GATEWAY_DEPS draco::draco Eigen3::Eigen Boost::headers prometheus-cpp::core Threads::Threads)
# The viewer's default folder is looked up in the source tree when run from elsewhere.
set_source_files_properties(gateway/web_root.cc PROPERTIES COMPILE_DEFINITIONS "HOLOCAP_SOURCE_DIR=\"${CMAKE_SOURCE_DIR}\"")
# simulate resolves its default rig and subject in the source tree when run from elsewhere.
set_source_files_properties(cli/simulate_command.cc PROPERTIES COMPILE_DEFINITIONS "HOLOCAP_SOURCE_DIR=\"${CMAKE_SOURCE_DIR}\"")
holocap_add_module(server
  SOURCES ${SERVER_CLI_SOURCES} ${SERVER_GATEWAY_SOURCES}
  DEPS holocap::atlas holocap::solver holocap::fusion holocap::core_cl holocap::capture holocap::calib CLI11::CLI11
  PRIVATE_DEPS nlohmann_json::nlohmann_json)

target_link_libraries(holocap_server PUBLIC ${SERVER_GATEWAY_DEPS})

# Calibration CLI (issue #10): holocap calibrate intrinsics|stereo.
set(SERVER_CALIBRATE_SOURCES
  cli/calibrate_command.cc)
target_sources(holocap_server PRIVATE ${SERVER_CALIBRATE_SOURCES})

# Learned correspondence training (issue #11): holocap train correspondences.
set(SERVER_TRAIN_SOURCES
  cli/train_command.cc)
target_sources(holocap_server PRIVATE ${SERVER_TRAIN_SOURCES})

# Live capture (issue #9): holocap capture (sources, synchroniser and recorder live in capture/).
set(SERVER_CAPTURE_SOURCES
  cli/capture_command.cc)
set_source_files_properties(cli/capture_command.cc PROPERTIES COMPILE_DEFINITIONS "HOLOCAP_SOURCE_DIR=\"${CMAKE_SOURCE_DIR}\"")
target_sources(holocap_server PRIVATE ${SERVER_CAPTURE_SOURCES})

# Processes (issue #8): shared-memory rings (ipc/), the gateway and reconstruct-worker roles and
# the supervisor (process/, holocap supervise; sd_notify through libsystemd).
find_package(PkgConfig REQUIRED)
pkg_check_modules(HOLOCAP_LIBSYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
set(SERVER_PROCESS_SOURCES
  ipc/shm_ring.cc
  ipc/mesh_message.cc
  process/mesh_playlist.cc
  process/restart_policy.cc
  process/child_process.cc
  process/supervisor_config.cc
  process/supervisor.cc
  cli/supervise_command.cc
  cli/gateway_command.cc
  cli/reconstruct_worker_command.cc)
target_sources(holocap_server PRIVATE ${SERVER_PROCESS_SOURCES})
target_link_libraries(holocap_server PRIVATE PkgConfig::HOLOCAP_LIBSYSTEMD)

# Live capture under the supervisor (issues #8 and #9): the capture-worker role, the frame ring's
# frame set message, the capture stats message and their Prometheus metrics in the gateway.
set(SERVER_LIVE_CAPTURE_SOURCES
  ipc/frame_set_message.cc
  ipc/capture_stats_message.cc
  gateway/capture_metrics.cc
  cli/capture_worker_command.cc)
set_source_files_properties(cli/capture_worker_command.cc PROPERTIES COMPILE_DEFINITIONS "HOLOCAP_SOURCE_DIR=\"${CMAKE_SOURCE_DIR}\"")
target_sources(holocap_server PRIVATE ${SERVER_LIVE_CAPTURE_SOURCES})

# Textured live stream (issue #8): the atlas JPEG beside the Draco geometry (OpenCV imgcodecs).
set(SERVER_TEXTURE_STREAM_SOURCES
  gateway/atlas_jpeg.cc)
target_sources(holocap_server PRIVATE ${SERVER_TEXTURE_STREAM_SOURCES})
target_link_libraries(holocap_server PRIVATE opencv_core opencv_imgcodecs)

add_executable(holocap main/holocap_main.cc)
target_link_libraries(holocap PRIVATE holocap::server)
