# The daemon's configuration for deploy/compose.yaml (mounted at /etc/occupancy/config.yaml).
# Every option is documented in deploy/config.example.yaml; check a file with `occupancy config check`.
cameras:
  - id: lobby
    name: Lobby
    source: rtsp://viewer:secret@192.168.1.20:554/stream1   # your camera (see deploy/README.md)
zenoh:
  mode: client                      # a client of the router service below
  connect: [tcp/zenoh-router:7447]
http:
  host: 0.0.0.0
  port: 8080
store:
  retention_days: 30
