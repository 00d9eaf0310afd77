# holocap serve --config configs/serve/demo.yaml   (or: holocap supervise --config ...)
# The live server as supervised processes: the supervisor creates the mesh ring, starts the
# reconstruct worker (producer) and the gateway (reader, network clients), and restarts either one
# when it crashes or stops sending heartbeats. Layout and policies: docs/ipc.md, server/README.md.
# Relative paths are relative to the working directory. Unknown keys are errors.
format: holocap-serve
version: 1

ring:                     # the shared-memory mesh ring reconstruct -> gateway (/dev/shm/NAME)
  name: ""                # "": holocap-<supervisor pid>-meshes
  slot_bytes: 4194304     # one encoded mesh + texture must fit (a 50k-triangle .drc is ~0.4 MB)
  slots: 8                # the producer overwrites the oldest slot; readers count what they skip

reconstruct:              # the producer: a replay of meshes, or the non-rigid Pipeline on a sequence
  meshes: ""              # holocap reconstruct --out folder (manifest.json); "": built-in sample
  sequence: ""            # a recorded sequence: reconstruct it live (raise start_timeout_ms: kernels
                          #   compile and warm up before the first heartbeat); excludes meshes
  pipeline_config: ""     # with sequence: configs/pipeline/reconstruct.yaml ("": defaults)
  fps: 0                  # 0: the manifest's fps (30 for the sample)
  loop: true
  position_bits: 12       # Draco quantisation
  texture: true           # with sequence: bake the atlas and stream it as a JPEG beside UVs in the .drc
                          #   (no vertex colour then; docs/stream-protocol.md "Texture"); false or left
                          #   out: vertex colour only. Replays of meshes and the sample are vertex colour.
                          #   A textured 270k-triangle mesh is 3.3 MB .drc + 1.0 MB JPEG: raise
                          #   ring.slot_bytes (8388608), else such frames go out in vertex colour
  texture_quality: 85     # the atlas JPEG's quality, 1-100
  max_triangles: 50000    # with sequence: simplify each streamed mesh to this budget (0: the
                          #   pipeline config's output.max_triangles); a textured 50k-triangle
                          #   frame is well under ring.slot_bytes

gateway:                  # HTTP + WebSocket (docs/stream-protocol.md)
  port: 8080              # 0: a free port, chosen once and kept across gateway restarts
  bind: 127.0.0.1         # 0.0.0.0 exposes the stream to the network
  token: ""               # "": $HOLOCAP_TOKEN, else a random one printed in the viewer URL
  web: ""                 # "": web/ of the source tree
  allow_origins: []       # []: http://127.0.0.1:PORT, http://localhost:PORT, http://[::1]:PORT
  max_clients: 32

supervisor:
  heartbeat_ms: 100             # each child stamps its heartbeat in the ring this often
  heartbeat_timeout_ms: 1000    # a running child silent this long is hung: SIGKILL, restart
  start_timeout_ms: 10000       # a new child must send its first heartbeat within this
  restart_backoff_ms: 100       # restart at once after a healthy run; after quick failures in a
  restart_backoff_max_ms: 5000  #   row wait 100, 200, 400 ... ms, up to this
  min_uptime_ms: 1000           # healthy this long counts as a healthy run
  standby: true                 # keep one prepared, waiting instance of each child: a restart
                                #   activates it (no process start-up, no re-encoding)
  stop_timeout_ms: 3000         # on SIGTERM: children get SIGTERM, then SIGKILL after this
  status_file: ""               # health JSON rewritten atomically ("": log and stdout only)
  status_interval_ms: 1000
