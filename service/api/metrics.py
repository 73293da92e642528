"""Prometheus metrics of one app, in its own ``CollectorRegistry`` (several apps may share a process).

Gauges and counters are read from the hub at scrape time (no per-frame work); the frame-to-count
latency histogram is fed by a counts subscription per camera (one ``observe`` per detection pass).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator

from prometheus_client import CollectorRegistry, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from service.hub import Hub, Unsubscribe
from service.known_good import failing_weights
from service.types import AdaptationState, CameraState, CountingPhase, CountSnapshot

LATENCY_BUCKETS = (0.01, 0.025, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5, 2.5, 5.0)


class ClientCounts:
    """Connected API clients by camera and kind (video, events, mjpeg); event-loop only."""

    def __init__(self) -> None:
        self.now: Counter[tuple[str, str]] = Counter()
        self.skips: Counter[str] = Counter()
        self.dropped: Counter[tuple[str, str]] = Counter()
        """Clients closed by the server because a send made no progress (``http.client_send_timeout_s``)."""

    def total(self, kind: str) -> int:
        return sum(n for (_, k), n in self.now.items() if k == kind)


_COUNTERS = {
    "frames_in": ("occupancy_frames_in", "Frames read from the source."),
    "frames_dropped": ("occupancy_frames_dropped", "Frames dropped (latest-frame-only buffers)."),
    "frames_encoded": ("occupancy_frames_encoded", "Frames encoded to H.264."),
    "detections_run": ("occupancy_detection_passes", "Detection passes run."),
    "detections_carried": (
        "occupancy_detections_carried",
        "Counts carried without a pass: the frame had not changed since the last pass.",
    ),
    "reconnects": ("occupancy_reconnects", "Source reconnections."),
    "bad_frames": ("occupancy_bad_frames", "Frames that failed to decode."),
}
"""Per-camera counters: ``CameraCounters`` field -> (metric name, help)."""


class _HubCollector(Collector):
    def __init__(self, hub: Hub, clients: ClientCounts) -> None:
        self.hub, self.clients = hub, clients

    def collect(self) -> Iterator[Metric]:
        cams = self.hub.cameras()
        fps = GaugeMetricFamily(
            "occupancy_camera_fps", "Measured source frame rate (frames/s).", labels=["camera"]
        )
        hz = GaugeMetricFamily(
            "occupancy_camera_detect_hz", "Detection passes per second.", labels=["camera"]
        )
        count = GaugeMetricFamily("occupancy_camera_count", "Latest people count.", labels=["camera"])
        smooth = GaugeMetricFamily(
            "occupancy_camera_smoothed_count", "Latest smoothed count.", labels=["camera"]
        )
        state = GaugeMetricFamily(
            "occupancy_camera_state", "1 for the camera's current state.", labels=["camera", "state"]
        )
        counters = {
            field: CounterMetricFamily(name, text, labels=["camera"])
            for field, (name, text) in _COUNTERS.items()
        }
        clients = GaugeMetricFamily(
            "occupancy_api_clients", "Connected API stream clients.", labels=["camera", "kind"]
        )
        skips = CounterMetricFamily(
            "occupancy_api_video_skips",
            "Times a slow video client skipped to the next keyframe.",
            labels=["camera"],
        )
        dropped = CounterMetricFamily(
            "occupancy_api_clients_dropped",
            "Stream clients closed because a send made no progress within http.client_send_timeout_s.",
            labels=["camera", "kind"],
        )
        adaptation = GaugeMetricFamily(
            "occupancy_adaptation_state",
            "1 for the state of the camera's background site adaptation (cameras with adaptation.enabled).",
            labels=["camera", "state"],
        )
        agreement = GaugeMetricFamily(
            "occupancy_adaptation_ap50",
            "AP50 agreement with the teacher on the held-back frames of the last adaptation.",
            labels=["camera", "weights"],
        )
        counting_ap50 = GaugeMetricFamily(
            "occupancy_counting_agreement_ap50",
            "AP50 agreement of the camera's SARM weights with the teacher (held-back frames while learning, "
            "the audits' rolling window once proven; absent before any).",
            labels=["camera"],
        )
        counting_detector = GaugeMetricFamily(
            "occupancy_counting_detector",
            "1 for the detector that counts the camera now.",
            labels=["camera", "detector"],
        )
        counting_phase = GaugeMetricFamily(
            "occupancy_counting_phase",
            "1 for the camera's counting phase (model.detector: auto).",
            labels=["camera", "phase"],
        )
        errors = CounterMetricFamily(
            "occupancy_hub_listener_errors",
            "Exceptions contained in hub listeners.",
            labels=["camera", "topic"],
        )
        for cam in cams:
            cid = cam.info.id
            fps.add_metric([cid], cam.fps_in)
            hz.add_metric([cid], cam.detect_hz)
            snap = cam.counts.latest
            if snap is not None:
                count.add_metric([cid], snap.count)
                smooth.add_metric([cid], snap.smoothed)
            current = cam.state
            for s in CameraState:
                state.add_metric([cid, s.value], 1.0 if s == current else 0.0)
            for name, family in counters.items():
                family.add_metric([cid], getattr(cam.counters, name))
            for kind in ("video", "events", "mjpeg"):
                clients.add_metric([cid, kind], self.clients.now[(cid, kind)])
                dropped.add_metric([cid, kind], self.clients.dropped[(cid, kind)])
            skips.add_metric([cid], self.clients.skips[cid])
            for topic in (cam.counts, cam.status, cam.video, cam.counting):
                errors.add_metric([cid, topic.name.split("/")[-1]], topic.listener_errors)
            counting = cam.counting.latest
            if counting is not None:
                if counting.agreement.ap50 is not None:
                    counting_ap50.add_metric([cid], counting.agreement.ap50)
                for detector in ("teacher", "sarm"):
                    counting_detector.add_metric(
                        [cid, detector], 1.0 if counting.detector == detector else 0.0
                    )
                for phase in CountingPhase:
                    counting_phase.add_metric([cid, phase.value], 1.0 if counting.phase == phase else 0.0)
            adapting = cam.adaptation
            if adapting is not None:
                for a in AdaptationState:
                    adaptation.add_metric([cid, a.value], 1.0 if a == adapting.state else 0.0)
                for which, figures in (("before", adapting.before), ("after", adapting.after)):
                    if figures is not None:
                        agreement.add_metric([cid, which], float(figures["ap50"]))
        yield from (fps, hz, count, smooth, state, *counters.values(), clients, skips, dropped, errors)
        yield from (adaptation, agreement, counting_ap50, counting_detector, counting_phase)
        yield from self._daemon_families()

    def _daemon_families(self) -> Iterator[Metric]:
        """Daemon-wide gauges: degraded parts, weights files that do not load, the MQTT link and the
        Zenoh link (each absent while it is off)."""
        parts = dict(self.hub.degraded)
        degraded = GaugeMetricFamily(
            "occupancy_degraded",
            "1 for each part not working fully (health's degraded map).",
            labels=["part"],
        )
        for part in sorted(parts):
            degraded.add_metric([part], 1.0)
        yield degraded
        weights = GaugeMetricFamily(
            "occupancy_weights_failing",
            "1 for each detector (model, or a camera id) whose configured weights file does not load: "
            "it runs the weights it loaded before, or at start the file's last good copy.",
            labels=["detector"],
        )
        for detector in failing_weights(parts):
            weights.add_metric([detector], 1.0)
        yield weights
        yield from self._mqtt_families()
        link = self.hub.zenoh_link
        if link is None:
            return
        yield GaugeMetricFamily(
            "occupancy_zenoh_link_up",
            "1 while the Zenoh session is open and, with connect endpoints, has a router or peer.",
            value=1.0 if link.up else 0.0,
        )
        neighbours = GaugeMetricFamily(
            "occupancy_zenoh_neighbours",
            "Routers and peers the Zenoh session is connected to.",
            labels=["kind"],
        )
        neighbours.add_metric(["router"], link.routers)
        neighbours.add_metric(["peer"], link.peers)
        yield neighbours

    def _mqtt_families(self) -> Iterator[Metric]:
        """The MQTT publisher's link and counters (absent while MQTT is off)."""
        read = self.hub.mqtt_stats
        if read is None:
            return
        mqtt = read()
        yield GaugeMetricFamily(
            "occupancy_mqtt_connected", "1 while the MQTT broker has accepted the session.",
            value=1.0 if mqtt.connected else 0.0,
        )  # fmt: skip
        for name, text, value in (
            ("occupancy_mqtt_connects", "MQTT sessions the broker accepted.", mqtt.connects),
            ("occupancy_mqtt_published", "MQTT messages the broker acknowledged (QoS 1).", mqtt.published),
            ("occupancy_mqtt_dropped", "MQTT events (line crossings, zone visits) dropped: the outbox "
             "(mqtt.outbox) was full while the broker was slow or away.", mqtt.dropped),
            ("occupancy_mqtt_coalesced", "Camera states superseded by a newer one before they were sent "
             "over MQTT (only the latest is kept).", mqtt.coalesced),
        ):  # fmt: skip
            yield CounterMetricFamily(name, text, value=value)
        yield GaugeMetricFamily(
            "occupancy_mqtt_waiting", "MQTT messages in the outbox or not yet acknowledged by the broker.",
            value=mqtt.waiting,
        )  # fmt: skip


class ApiMetrics:
    """The registry behind ``GET /metrics``."""

    def __init__(self, hub: Hub, clients: ClientCounts) -> None:
        self.hub = hub
        self.registry = CollectorRegistry(auto_describe=True)
        self.registry.register(_HubCollector(hub, clients))
        self.latency = Histogram(
            "occupancy_frame_to_count_latency_seconds",
            "Time from a frame's arrival to its count.",
            ["camera"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self._unsubscribe: list[Unsubscribe] = []

    def start(self) -> None:
        """Subscribe to every camera's counts (the listener only observes a float: it never blocks)."""
        for cam in self.hub.cameras():
            child = self.latency.labels(cam.info.id)

            def observe(snap: CountSnapshot, child: Histogram = child) -> None:
                if not snap.carried:  # a carried count took no pass: it is not a detection's latency
                    child.observe(snap.latency_s)

            self._unsubscribe.append(cam.counts.subscribe(observe))

    def stop(self) -> None:
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []
