"""Publishers: the daemon's outputs that read the hub (``service.hub``) and never touch the pipeline.

- :mod:`service.publishers.zenoh` - ``ZenohPublisher``: counts, detections, status and H.264 video
  over Eclipse Zenoh, with queryables for the latest count and the history.
- :mod:`service.publishers.zenoh_session` - session configuration and a session kept open with
  retry and backoff (also used by ``occupancy aggregate``).
- :mod:`service.publishers.zenoh_wire` - what goes on the wire: the video attachment and the
  history query's parameters and reply.
- :mod:`service.publishers.rtsp` - ``RtspPublisher``: each camera's H.264 at
  ``rtsp://HOST:PORT/{camera}``, through GStreamer's gst-rtsp-server in a child process
  (:mod:`service.publishers.rtsp_sidecar`, run by the system Python with ``python3-gi``).
- :mod:`service.publishers.mqtt` - ``MqttPublisher``: counts, states, line crossings and zone visits
  over MQTT with Home Assistant discovery (:mod:`~service.publishers.mqtt_topics` the topics and
  payloads, :mod:`~service.publishers.mqtt_discovery` the discovery messages,
  :mod:`~service.publishers.mqtt_link` the paho-mqtt connection, :mod:`~service.publishers.mqtt_health`
  what health shows).
- :mod:`service.publishers.buffers` - the bounded hand-over buffers between the frame path and the
  publisher threads.

Nothing is imported here so that ``import service.publishers`` stays cheap.
"""
