# holocap serve --config configs/serve/capture.yaml   (or: holocap supervise --config ...)
# The live server with a capture process: the supervisor creates the mesh ring plus, for capture,
# a frame ring and a capture stats ring, and supervises three children:
#   capture-worker      runs a CaptureSession over the rig's source: maps (replay:, sim:, aravis:,
#                       usb:), publishes every synchronised frame set into the frame ring and its
#                       per-bar counters into the stats ring;
#   reconstruct-worker  as in demo.yaml (meshes, sequence, or the live frame ring: reconstruct.source);
#   gateway             streams the meshes and serves the capture counters on GET /metrics
#                       (holocap_capture_frames_total{bar="bar0"} ...; docs/stream-protocol.md).
# Each is restarted on a crash or a missed heartbeat; the capture counters and frame ids carry on
# across a capture-worker restart. Layout and policies: docs/ipc.md, server/README.md.
# Relative paths are relative to the working directory. Unknown keys are errors.
format: holocap-serve
version: 1

ring:                     # the mesh ring reconstruct -> gateway; the capture rings are named after it
  name: ""                # "": holocap-<pid>-meshes, holocap-<pid>-frames, holocap-<pid>-capture-stats
  slot_bytes: 8388608     # one .drc + atlas JPEG: a textured 270k-triangle studio8-small mesh is 3.3 MB + 1.0 MB
  slots: 8

capture:                  # present with a rig: the capture process runs
  # A rig.yaml with a source: map per sensor (docs/formats.md "rig.yaml source"), e.g. each bar
  # replaying its own sensor of a recorded take in real time, looping:
  #   sensors:
  #     - id: bar0
  #       source: {depth: "replay:takes/walk?loop=1"}
  #       depth: {...}            # as in configs/rig/studio8-small.yaml
  # or Aravis bars:  source: {depth: "aravis:Aravis-Fake-BAR0", color: "aravis:Aravis-Fake-BAR0C"}
  rig: capture-rig.yaml
  fps: 30                 # the rig's nominal frame rate (the synchroniser's period and watchdog)
  frame_slot_bytes: 0     # 0: sized from the rig (every view's depth + colour + mask; studio8-small
                          #   7.7 MB); a set that does not fit is an error naming both sizes
  frame_slots: 4          # the capture worker overwrites the oldest; readers take the newest, skips counted
  stats_interval_ms: 500  # the counters on /metrics are at most this old

reconstruct:              # the producer of meshes (see demo.yaml for every key)
  source: capture         # the Pipeline on the newest frame set of the frame ring (skipped sets are
                          #   counted in the health JSON); leave out to stream meshes/sequence/sample
  pipeline_config: ""     # configs/pipeline/reconstruct.yaml ("": defaults)
  texture: true           # bake the atlas and stream it as a JPEG (false or left out: vertex colour)
  texture_quality: 85     # the atlas JPEG's quality, 1-100
  max_triangles: 50000    # simplify each streamed mesh to this budget (0: the pipeline config's)

gateway:
  port: 8080
  bind: 127.0.0.1
  token: ""               # "": $HOLOCAP_TOKEN, else a random one printed in the viewer URL

supervisor:
  heartbeat_ms: 100
  heartbeat_timeout_ms: 1000    # the capture loop's stall limit is max(this, 3 x stats_interval_ms, 2 s)
  start_timeout_ms: 120000      # the Pipeline compiles and warms up its kernels before its first heartbeat
  standby: true                 # the capture standby loads the rig only; it opens the devices when activated
  status_file: ""
