# fisheye occupancy - example daemon configuration (every option, with its default).
# Check a file with:  occupancy config check FILE     (exit 2 and file:line:column of the first error)
# Run it with:        occupancy serve --config FILE    (flags override the file)
# Unknown keys are errors. Times are seconds, sizes pixels, unless a name says otherwise.

cameras:                          # the cameras; ids must be unique
  - id: lobby                     # letters, digits, '-' and '_' (used in URLs and Zenoh keys)
    name: Lobby                   # shown on the dashboard; defaults to the id
    # rtsp:// or rtsps:// URL, http(s):// (MJPEG or HLS .m3u8), a video file, an image folder or
    # glob (played in name order), or a V4L2 device such as /dev/video0.
    # Credentials in the URL never appear in logs, status messages or API answers.
    source: rtsp://viewer:secret@192.168.1.20:554/stream1
    rtsp_transport: tcp           # tcp | udp (tcp survives NAT and packet loss)
    loop: false                   # files and image sequences: start again at the end
    weights: null                 # this camera's own SARM weights (e.g. from `occupancy adapt`); null: model.weights
    fps: null                     # cap on frames taken per second (null: every frame)
    roi:                          # region of interest in the camera's own pixels (null: all)
      type: circle                # circle: cx, cy, r
      cx: 1024
      cy: 1024
      r: 1000
    enabled: true                 # false keeps the camera in the file without running it
    open_timeout_s: 10.0          # give up opening the source after this long
    stall_timeout_s: 5.0          # no frame this long: state 'stalled', then reopen
    reconnect_min_s: 1.0          # first reconnect delay; doubles each try (+-25 % jitter, kept
                                  # between reconnect_min_s and reconnect_max_s)
    reconnect_max_s: 5.0         # longest reconnect delay
    max_failures: null            # failed opens in a row before 'failed' (null: retry forever
                                  # for live sources, 3 for files and image sequences)
    zones:                        # named regions: people inside (box centres) and their dwell times
      - id: desk                  # letters, digits, '-' and '_'; unique per camera
        type: polygon             # polygon: points; circle: cx, cy, r (the camera's own pixels)
        points: [[300, 300], [900, 300], [900, 700], [300, 700]]
    lines:                        # named counting lines (doorways) with in/out totals
      - id: door
        points: [[40, 900], [40, 1150]]   # two different points in the camera's own pixels
        in_side: right            # left | right of the first point -> second, as seen on the image
    tracking:                     # people tracked across frames (models.track), as `occupancy detect
                                  # --track` does: the tracker also gets the boxes down to a third of
                                  # model.conf_threshold; counts and published boxes stay at or over it
      enabled: true               # track ids on boxes, zones and lines; false: plain per-frame boxes
      count: detections           # detections: boxes of each pass inside the ROI (default);
                                  # tracks: confirmed tracks inside the ROI (steadier)
      hold_passes: 5              # count tracks: a track missed this many passes still counts
      confirm_hits: 2             # matched passes before a new track is confirmed (and gets an id)
      appearance: true            # colours under each box: a lost track is not taken by other clothes
      max_lost: 15                # passes a track survives unseen before it is dropped
      line_hysteresis_px: 6.0     # dead band either side of a line: jitter in it never counts
      zone_exit_after_s: 2.0      # unseen this long: the person has left the zone
    adaptation:                   # how SARM learns this camera (service.adaptation): the daemon
                                  # collects its frames, runs `occupancy adapt` on them at nice 19 and
                                  # keeps the result when it agrees better with the teacher; under
                                  # model.detector auto, SARM counts once it passes model.auto's bar.
                                  # Files in {data_dir}/adaptation/{id}/ (frames deleted after success)
      enabled: null               # null: on with detector auto, off with sarm/teacher; false: no learning
      frames: 48                  # distinct frames to collect first (a fifth are held back to check)
      interval_s: 3               # seconds between collected frames (48 frames: under 3 minutes)
      min_change: 2.0             # a frame this close to the last one kept (mean grey levels at a lit room's contrast) is skipped
      burst: 5                    # each held-back frame taken as a burst of this many (1: none); the
                                  # teacher's counts of it are refined across the burst for the check
      burst_gap_s: 0.2            # seconds between a burst's frames
      burst_all: false            # every frame a burst: training labels refined too (better in the
                                  # dark; five times the labelling)
      minutes: 8                  # fine-tuning budget of one round
      threads: 1                  # threads of the adaptation process
      nice: 19                    # its niceness (19: only CPU the daemon leaves)
      min_gain: 0.02              # AP50 agreement gain needed to use the adapted weights
      repeat_h: 0                 # adapt again with fresh frames after this many hours (0: once)
      retry_min_s: 30             # a failed adaptation is tried again after this long (doubling) ...
      retry_max_s: 3600           # ... up to this long between tries ...
      max_retries: 8              # ... at most this many times in a row (null: forever)
      max_bytes: 200000000        # most bytes the collected frames may take
      keep_frames: false          # keep the frames after a successful adaptation
  - id: meeting
    source: /var/lib/occupancy/meeting.mp4
    loop: true
    roi:
      type: polygon               # polygon: a person counts when the box centre is inside
      points: [[100, 100], [1900, 100], [1900, 1900], [100, 1900]]

model:                            # the detector (SARM rotated-YOLO + ONMS)
  detector: auto                  # auto: the teacher counts a camera while SARM learns it, then SARM
                                  # (audited); sarm | teacher: one detector only
  auto:                           # how auto decides (service.counting)
    min_agreement: 0.8            # AP50 agreement with the teacher SARM needs on a camera to count it
    max_count_error: 0.5          # and SARM counting at most this many too many or too few a frame on average
    max_count_mae: 1.5            # and at most this mean absolute count difference a frame
    audit_interval_s: 60          # a proven camera: the teacher checks one frame this often
    audit_window: 30              # the rolling agreement is over this many checks
    teacher_hz: 0.5               # teacher passes a second per learning camera (the rest: adaptation)
    min_brightness: 80            # checks abstain on darker frames (the teacher fails in the dark)
    max_noise: 4.0                # and on noisier ones
  weights: null                   # a .pt (or .onnx with backend onnxruntime); null: bundled default;
                                  # reloaded without a restart when the file changes or on SIGHUP
  variant: null                   # refuse weights of another variant (null: any)
  input_size: null                # square network input, a multiple of 32 (null: the weights' own)
  backend: torch                  # torch | onnxruntime
  device: cpu                     # torch device: cpu, cuda, cuda:1 ...
  conf_threshold: null            # counting threshold (null: the weights' own)
  nms_threshold: null             # ONMS rotated-IoU threshold (null: the weights' own)
  box_merge: true                 # refit kept boxes to the candidates ONMS suppressed (same count)
  radial_angles: true             # boxes away from the fisheye centre take the radial angle (off: not a fisheye)
  detect_hz: null                 # detection passes per second per camera (null: as fast as it can)
  max_carry_s: 2.0                # a camera whose picture did not change is not detected again (its
                                  # count stands, marked carried) but at least this often; 0: every frame
  min_change: 0.2                 # mean grey-level change of 64x64 thumbnails under which a frame has not changed
  threads: null                   # torch intra-op threads (null: cores minus one)
  smoothing_window: 5             # the smoothed count is the median of this many last counts

video:                            # the annotated H.264 stream, one encoder per camera
  max_side: 1024                  # longest side of the output (scaled down only)
  fps: null                       # cap on the output frame rate (null: the source's)
  bitrate_kbps: 2000              # target bit rate
  gop: 30                         # frames from one keyframe to the next (fixed; SPS/PPS on each)
  preset: ultrafast               # x264 preset: ultrafast superfast veryfast faster fast medium
  jpeg_quality: 80                # snapshots and the MJPEG stream

zenoh:                            # Eclipse Zenoh publishing
  enabled: true
  mode: peer                      # peer | client (of a router) | router
  listen: []                      # empty: loopback only (peer tcp/127.0.0.1:any, router
                                  # tcp/127.0.0.1:7447); the network only when listed, e.g.
                                  # [tls/0.0.0.0:7447] (or tcp/0.0.0.0:7447: no encryption, no auth)
  connect: []                     # e.g. [tcp/router.local:7447] or [tls/router.local:7447]
  scouting: false                 # multicast discovery of peers
  key_prefix: occupancy           # keys: {prefix}/{camera}/count, detections, video, status
  publish_video: true             # H.264 access units on {prefix}/{camera}/video
  tls: null                       # certificates (PEM) for tls/ endpoints, e.g.
  #   root_ca_certificate: /etc/occupancy/ca.pem      # trust: to connect to tls/, or check mTLS clients
  #   listen_certificate: /etc/occupancy/box.pem      # this box's certificate on tls/ listen endpoints
  #   listen_private_key: /etc/occupancy/box.key
  #   connect_certificate: null                       # this box's client certificate (mutual TLS)
  #   connect_private_key: null
  #   enable_mtls: false                              # true: only clients with a CA-signed certificate
  #   verify_name_on_connect: true                    # the server certificate must name the host
  config_file: null               # a zenoh JSON5 file (access_control, transport/auth usrpwd ...)
                                  # the settings above are applied over (docs/DAEMON.md#zenoh-security)

http:                             # HTTP/WebSocket API and the web pages
  enabled: true
  host: 127.0.0.1                 # 0.0.0.0 for every interface
  port: 8080                      # 0: any free port
  token: null                     # bearer token for the API (OCCUPANCY_TOKEN overrides); never printed
  open_health: true               # /api/v1/health without the token (then only {"status": ok|degraded})
  open_metrics: false             # /metrics without the token
  allowed_hosts: []               # Host names served besides localhost, 127.0.0.1, [::1] and the bound
                                  # address (any IP address when host is 0.0.0.0), e.g.
                                  # [occupancy.local, "*.site.example"]; others get 421 (DNS
                                  # rebinding); "*" turns the check off (behind a proxy that checks Host)
  allowed_origins: []             # browser origins allowed on WebSockets and non-GET requests besides
                                  # same-origin pages of the allowed hosts, e.g. [https://dash.example]
  cors_origins: []                # origins of other sites that may read the API (CORS; WebSockets too)
  max_video_clients: 32           # concurrent video WebSockets (1013 past it); MJPEG: as many again (503)
  max_event_clients: 256          # concurrent events WebSockets (1013 past it)
  client_send_timeout_s: 5.0      # a stream client that takes no data this long is closed, its slot freed
  max_body_bytes: 65536           # larger request bodies get 413
  shutdown_timeout_s: 3.0         # grace period for open connections on exit

store:                            # SQLite count history in data_dir (WAL)
  enabled: true
  retention_days: 30              # rows older than this are deleted
  flush_interval_s: 1.0           # rows are committed in one batch this often; a SIGKILL loses at
                                  # most this long of counts (nothing on SIGTERM)

hls:                              # HLS for players without MSE (Safari before iOS 17.1, TVs, VLC)
  enabled: true                   # GET /api/v1/cameras/{id}/hls/index.m3u8
  segment_s: 1.0                  # shortest segment; it ends at a keyframe (whole GOPs: see video.gop)
  part_s: 0.2                     # Low-Latency HLS partial segments at most this long; 0: off
  playlist_segments: 6            # segments listed (sliding window)
  idle_stop_s: 30.0               # stop cutting a camera's segments this long after the last request

rtsp:                             # rtsp://HOST:PORT/{camera} (VLC, ffmpeg, NVRs, Home Assistant)
  enabled: false                  # or: occupancy serve --rtsp HOST:PORT
  # host: 0.0.0.0                 # address to bind; http.host when unset
  port: 8554
  user: occupancy                 # with http.token set: RTSP basic auth, this user, the token as password
  python: /usr/bin/python3        # runs gst-rtsp-server (apt: python3-gi gir1.2-gst-rtsp-server-1.0)

mqtt:                             # MQTT and Home Assistant discovery (docs/MQTT.md)
  enabled: false                  # or: occupancy serve --mqtt HOST:PORT
  host: 127.0.0.1                 # the broker
  port: null                      # null: 1883, or 8883 with TLS
  client_id: null                 # null: the node id; unique on the broker
  username: null                  # e.g. occupancy
  password_file: null             # e.g. /run/secrets/mqtt (first line); never printed or logged
  keepalive_s: 60                 # the broker sends the last will (offline) ~1.5x this after a loss
  tls: false                      # on by itself with tls_ca_certs or tls_client_cert
  tls_ca_certs: null              # CA (PEM) of the broker's certificate; null: the system's CAs
  tls_client_cert: null           # this box's certificate (PEM), for brokers that ask for one
  tls_client_key: null            # its private key (PEM, no passphrase)
  tls_insecure: false             # true: accept a certificate for another host name (CA still checked)
  base_topic: occupancy           # {base}/status, {base}/{camera}/count, state, zones/..., lines/...
  discovery: true                 # Home Assistant: one device per camera
  discovery_prefix: homeassistant # Home Assistant's discovery prefix (birth message: {prefix}/status)
  node_id: null                   # null: base_topic with / as _; boxes on one broker need their own
  outbox: 1000                    # crossings and visits kept while the broker is away (then dropped)
  reconnect_min_s: 1.0            # first delay before reconnecting, doubling to
  reconnect_max_s: 30.0

data_dir: ./occupancy-data        # writable folder for history.sqlite3
log_level: info                   # debug | info | warning | error
adaptation_slots: 1               # adaptation processes at once (other cameras wait their turn)
frame_path_nice: 5                # niceness added to decode/encode threads: when the CPU is short
                                  # the detector (the counts) gets it first; 0 treats them alike
