"""The one wiring module: config -> hub -> store -> sources -> pipeline -> publishers -> API.

``Daemon(config).start()`` runs everything in threads of this process and returns; ``stop()`` shuts
it down in reverse order (sources, pipeline, publishers, API, then the history flush).
``run_until_signal`` is what ``occupancy serve`` calls: it owns SIGTERM/SIGINT handling.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from clients.backoff import Backoff
from service.adaptation import SiteAdapter, adapt_command
from service.adaptation.site import AdaptCommand
from service.config.load import resolve_token
from service.config.model import CameraConfig, DaemonConfig
from service.counting import CameraCounting, FloorTeacher
from service.counting.teacher import TEACHER_WORK_SIDE
from service.errors import OccupancyError, StoreError, UsageError
from service.hub import Hub
from service.known_good import KnownGoodWeights
from service.pipeline import BatchDetector, Pipeline
from service.reload import WeightsWatcher
from service.sources import SourceReader, StallWatchdog, redact_url
from service.store import HistoryStore
from service.systemd_notify import SystemdNotifier
from service.types import AdaptationState, CameraInfo, CameraState, CountingPhase, CountingStatus

log = logging.getLogger(__name__)

STOP_BUDGET_S = 4.0
"""``stop()`` returns within about this many seconds (SIGTERM must end the process within 5 s)."""
HEALTHY_COUNT_AGE_S = 60.0
"""A streaming camera without a count for this long makes the daemon unhealthy (watchdog)."""
STORE_RETRY_MIN_S, STORE_RETRY_MAX_S = 1.0, 10.0
"""Delays between tries to open a history database that could not be opened at start (a full or
read-only data dir): from 1 s doubling to 10 s, so history is back within about 10 s of the fix."""


def default_torch_threads() -> int:
    """Intra-op threads for the detector: every core but one, which the frame path needs.

    Measured on the 2-core box: two threads spinning against the decode/encode threads cost six
    times the CPU of one thread for the same pass (BENCHMARKS.md, Pipeline).
    """
    return max(1, (os.cpu_count() or 1) - 1)


def load_configured_detector(config: DaemonConfig, weights: Path | None = None) -> BatchDetector:
    """The detector the ``model`` section names (``models.load_detector`` or ``models.load_teacher``);
    with ``weights`` (a camera's own file), the SARM model from that file at its own variant and size."""
    import models

    m = config.model
    threads = m.threads or default_torch_threads()
    if weights is None and m.detector == "teacher":
        return models.load_teacher(m.conf_threshold, m.nms_threshold, threads=threads, box_merge=m.box_merge)
    own = weights is not None
    return models.load_detector(
        weights=weights if own else m.weights,
        variant=None if own else m.variant,
        input_size=None if own else m.input_size,
        device=m.device,
        backend=m.backend,
        conf_threshold=m.conf_threshold,
        nms_threshold=m.nms_threshold,
        box_merge=m.box_merge,
        radial_angles=m.radial_angles,
        threads=threads,
    )


def load_auto_teacher(config: DaemonConfig) -> FloorTeacher:
    """The teacher of ``model.detector: auto``: loaded with its floor at the adaptation's (its boxes
    between that and its counting threshold are the audits' ignored ones). Raises what
    ``models.load_teacher`` raises (``models.WeightsError`` for a missing or damaged file)."""
    import models
    from models.teacher import TeacherConfig
    from models.train.adapt import AdaptConfig

    floor, conf = AdaptConfig().floor, TeacherConfig().conf_threshold
    threads = config.model.threads or default_torch_threads()
    teacher = models.load_teacher(
        floor, config.model.nms_threshold, threads=threads, box_merge=config.model.box_merge
    )
    return FloorTeacher(teacher, conf, floor)


def fixed_counting(detector: str) -> CountingStatus:
    """The ``counting`` status of a camera under ``model.detector: sarm`` or ``teacher`` (no lifecycle)."""
    who = "the teacher" if detector == "teacher" else "SARM"
    return CountingStatus(detector, CountingPhase.PROVEN, since=time.time(),
                          reason=f"counting with {who} only (model.detector: {detector})")  # fmt: skip


def web_root() -> Path | None:
    """``clients/web`` (the dashboard and viewer pages), found without importing ``clients``."""
    spec = importlib.util.find_spec("clients")
    if spec is None or spec.origin is None:
        return None
    folder = Path(spec.origin).parent / "web"
    return folder if folder.is_dir() else None


def camera_infos(config: DaemonConfig) -> list[CameraInfo]:
    """The enabled cameras as the API shows them (source URLs without credentials)."""
    return [
        CameraInfo(
            id=c.id,
            name=c.name,
            source=redact_url(c.source),
            roi=c.roi.model_dump() if c.roi is not None else None,
            zones=tuple(z.id for z in c.zones),
            lines=tuple(line.id for line in c.lines),
        )
        for c in config.cameras
        if c.enabled
    ]


@dataclass
class _Part:
    """A started optional part (publisher, API server) and how to stop it."""

    name: str
    stop: Any


class Daemon:
    """The whole daemon in-process (for ``occupancy serve``, ``occupancy demo`` and tests).

    Attributes after ``start()``: ``hub`` (live state), ``store`` (history; None when disabled; when
    the database cannot be opened it retries in the background and ``hub.degraded["store"]`` says
    why until it opens), ``pipeline``,
    ``readers`` (one ``SourceReader`` per camera), ``http_port`` (the bound port, None without HTTP),
    ``zenoh`` (the publisher, None when disabled or not installed).
    """

    def __init__(
        self,
        config: DaemonConfig,
        *,
        detector: BatchDetector | None = None,
        load_teacher: Callable[[DaemonConfig], FloorTeacher] = load_auto_teacher,
        adapt_command: AdaptCommand = adapt_command,
    ) -> None:
        """``detector``: a SARM detector to count with instead of the configured weights;
        ``load_teacher`` and ``adapt_command``: how the auto teacher is loaded and what the adaptation
        child runs (``service.adaptation.site.adapt_command``; tests run other real programs)."""
        cameras = [c for c in config.cameras if c.enabled]
        if not cameras:
            raise UsageError("no cameras configured: give --source or a config file with cameras")
        self.config = config
        self.cameras = cameras
        self.hub = Hub(camera_infos(config))
        self._detector = detector
        self._load_auto_teacher, self._adapt_command = load_teacher, adapt_command
        self.known_good = KnownGoodWeights(config, load_configured_detector, self.hub.degraded)
        """Loads the configured weights files, keeping and falling back to last good copies."""
        self.store: HistoryStore | None = None
        self.pipeline: Pipeline | None = None
        self.readers: list[SourceReader] = []
        self.watchdog: StallWatchdog | None = None
        self.http_port: int | None = None
        self.api_server: Any = None
        self.weights_watcher: WeightsWatcher | None = None
        self.adapters: dict[str, SiteAdapter] = {}
        """Background site adaptation of each camera that adapts (``service.adaptation``)."""
        self.countings: dict[str, CameraCounting] = {}
        """Each camera's auto lifecycle under ``model.detector: auto`` (``service.counting``)."""
        self.teacher: FloorTeacher | None = None
        """The auto teacher (None outside auto, or when it did not load: ``hub.degraded["teacher"]``)."""
        self.zenoh: Any = None
        self.rtsp: Any = None
        """The RTSP publisher (``service.publishers.rtsp.RtspPublisher``) once serving, else None."""
        self.mqtt: Any = None
        """The MQTT publisher (``service.publishers.mqtt.MqttPublisher``) with ``mqtt.enabled``, else None."""
        self._parts: list[_Part] = []
        self._stopped = threading.Event()
        self._started = False

    # -- start --------------------------------------------------------------------------------
    def start(self) -> Daemon:
        cfg = self.config
        cfg.http.token = resolve_token(cfg.http)  # the environment's wins, as in the API; never printed
        detector = self._detector or self.known_good.model_detector(self._model_weights())
        self.adapters = self._site_adapters()
        own = self._own_detectors()
        if cfg.model.detector == "auto":
            self.teacher = self._load_teacher()
            self.countings = self._countings(detector, own)
        else:
            for hub_cam in self.hub.cameras():
                hub_cam.counting.publish(fixed_counting(cfg.model.detector))
        self._start_store()
        sinks = [self.store.record] if self.store is not None else []
        line_totals = self._stored_line_totals()
        self.pipeline = Pipeline(
            self.cameras,
            self.hub,
            detector,
            cfg.model,
            cfg.video,
            sinks=sinks,
            nice=cfg.frame_path_nice,
            camera_detectors=own,
            line_totals=line_totals,
            teacher=self.teacher,
            countings=self.countings,
        )
        self._start_weights_watcher()
        input_size = int(getattr(detector, "input_size", 0) or 0)
        work_side = max(cfg.video.max_side, input_size)
        if cfg.model.detector in ("auto", "teacher"):
            work_side = max(work_side, TEACHER_WORK_SIDE)
        for camera in self.cameras:
            cam = self.hub.get(camera.id)
            assert cam is not None
            mailbox = self.pipeline.mailbox(camera.id)
            self.readers.append(
                SourceReader(camera, cam, mailbox, work_side=work_side, nice=cfg.frame_path_nice)
            )
        self.watchdog = StallWatchdog(self.readers)
        self.pipeline.start()
        for reader in self.readers:
            reader.start()
        self.watchdog.start()
        self._start_adapters()
        self._started = True
        try:
            if cfg.zenoh.enabled:
                self._start_zenoh()
            self._start_mqtt(line_totals)
            if cfg.http.enabled:
                self._start_http()
            self._start_rtsp()
        except BaseException:
            self.stop()
            raise
        log.info(
            "daemon running: %d camera(s)%s",
            len(self.cameras),
            f", http port {self.http_port}" if self.http_port else "",
        )
        return self

    def _own_detectors(self) -> dict[str, BatchDetector]:
        """The detectors of the cameras with their own weights: ``cameras[].weights``, or an adapting
        camera's adapted weights (else the ones it starts from). Adapted weights that do not load are
        dropped and the camera learns again from its starting ones."""
        own = {c.id: self.known_good.start(c.id, c.weights) for c in self.cameras if c.weights is not None}
        for camera_id, adapter in self.adapters.items():
            path = adapter.weights_to_run()
            if path == adapter.site:
                try:
                    own[camera_id] = load_configured_detector(self.config, path)
                    continue
                except Exception as err:
                    adapter.discard_site(str(err))
            own[camera_id] = self.known_good.start(camera_id, adapter.weights_to_run())
        return own

    def _load_teacher(self) -> FloorTeacher | None:
        """The auto teacher, or None (SARM counts every camera; health says degraded, and why)."""
        try:
            return self._load_auto_teacher(self.config)
        except Exception as err:
            reason = f"the teacher did not load ({err}); every camera counts with SARM"
            log.error("%s", reason)
            self.hub.degraded["teacher"] = reason
            return None

    def _countings(self, detector: BatchDetector, own: dict[str, BatchDetector]) -> dict[str, CameraCounting]:
        """Each camera's auto lifecycle, restored from ``{data_dir}/adaptation/{camera}/counting.json``."""
        countings = {}
        for camera in self.cameras:
            adapter = self.adapters.get(camera.id)
            sarm = own.get(camera.id, detector)
            cam = self.hub.get(camera.id)
            assert cam is not None
            counting = CameraCounting(
                camera.id,
                self.config.model.auto,
                self.config.data_dir / "adaptation" / camera.id,
                sarm_conf=float(sarm.conf_threshold),
                teacher_conf=self.teacher.conf_threshold if self.teacher else 0.35,
                teacher_floor=self.teacher.floor if self.teacher else 0.2,
                teacher=self.teacher is not None,
                teacher_problem=self.hub.degraded.get("teacher", ""),
                learns=adapter is not None,
                sarm_ready=self._sarm_ready(camera, adapter),
                publish=cam.counting.publish,
                on_drift=adapter.on_drift if adapter else None,
            )
            if adapter is not None:
                adapter.counting = counting
            cam.counting.publish(counting.status)
            countings[camera.id] = counting
        return countings

    @staticmethod
    def _sarm_ready(camera: CameraConfig, adapter: SiteAdapter | None) -> bool:
        """Whether the weights a camera runs now are the ones its proven phase was reached with."""
        if adapter is None:
            return camera.weights is not None
        return adapter.status.state == AdaptationState.ADAPTED

    def _start_weights_watcher(self) -> None:
        """Watch the weights files in use (``service.reload``) unless a detector was passed in."""
        assert self.pipeline is not None
        files = {c.id: c.weights for c in self.cameras if c.weights is not None}
        files.update({camera_id: adapter.init for camera_id, adapter in self.adapters.items()})
        if self._detector is None and self.config.model.detector in ("sarm", "auto"):
            files[""] = self._model_weights()
        if not files:
            return

        def load(key: str, path: Path) -> BatchDetector:
            if key in self.adapters:  # its adapted weights while they belong to this file
                path = self.adapters[key].weights_to_run(path)
            return self.known_good.reload(key, path)

        self.weights_watcher = WeightsWatcher(files, load, self.pipeline.detect.swap)
        self.weights_watcher.start()
        self._parts.append(_Part("weights-watch", self.weights_watcher.stop))

    def reload_weights(self) -> None:
        """Reload every weights file in use now (what SIGHUP does)."""
        if self.weights_watcher is not None:
            self.weights_watcher.reload()

    def _model_weights(self) -> Path:
        """The SARM weights file of the ``model`` section (``model.weights``, else the bundled one)."""
        from models.detector import DEFAULT_WEIGHTS

        return self.config.model.weights or DEFAULT_WEIGHTS

    def _site_adapters(self) -> dict[str, SiteAdapter]:
        """A ``SiteAdapter`` for each camera with ``adaptation.enabled``, in ``{data_dir}/adaptation/{id}``."""
        adapters = {}
        slots = threading.Semaphore(self.config.adaptation_slots)
        for c in self.cameras:
            if self.config.adapts(c):
                init = c.weights or self._model_weights()
                folder = self.config.data_dir / "adaptation" / c.id
                adapters[c.id] = SiteAdapter(
                    c.id, c.adaptation, folder, init, command=self._adapt_command, slots=slots
                )
        return adapters

    def _start_adapters(self) -> None:
        assert self.pipeline is not None
        for camera_id, adapter in self.adapters.items():
            cam = self.hub.get(camera_id)
            assert cam is not None
            adapter.start(
                cam,
                self.pipeline.mailbox(camera_id),
                functools.partial(load_configured_detector, self.config),
                functools.partial(self.pipeline.detect.swap, camera_id),
            )
            self._parts.append(_Part("adaptation", adapter.stop))

    def _stored_line_totals(self) -> dict[str, dict[str, tuple[int, int]]]:
        """The counting lines' in/out totals from the history database (empty when there is none)."""
        if self.store is None:
            return {}
        try:
            return self.store.line_totals()
        except StoreError as err:
            log.warning("line totals not restored: %s", err)
            return {}

    def _start_store(self) -> None:
        store_cfg = self.config.store
        if not store_cfg.enabled:
            return
        self.store = HistoryStore(
            self.config.data_dir,
            retention_days=store_cfg.retention_days,
            flush_interval_s=store_cfg.flush_interval_s,
            on_degraded=self._store_degraded,
            open_retry=Backoff(STORE_RETRY_MIN_S, STORE_RETRY_MAX_S).next,
        )
        # not opened: the store has logged why, health says so, its writer retries in the background
        self.store.start()
        self._parts.append(_Part("store", self.store.close))

    def _store_degraded(self, reason: str | None) -> None:
        if reason:
            self.hub.degraded["store"] = reason
        else:
            self.hub.degraded.pop("store", None)

    def _start_zenoh(self) -> None:
        try:
            module = importlib.import_module("service.publishers.zenoh")
        except ModuleNotFoundError as err:
            log.warning("Zenoh publishing is enabled but not available here (%s)", err)
            self.hub.degraded["zenoh"] = "not installed"
            return
        self.zenoh = module.ZenohPublisher(self.hub, self.config.zenoh, self.store)
        self.zenoh.start()
        self._parts.append(_Part("zenoh", self.zenoh.close))

    def _start_mqtt(self, line_totals: dict[str, dict[str, tuple[int, int]]]) -> None:
        """The MQTT publisher when ``mqtt.enabled`` (it connects in the background; health shows the
        link: ``outputs.mqtt``, and ``degraded.mqtt`` while it is not connected)."""
        from service.publishers.mqtt_health import report_mqtt

        if not self.config.mqtt.enabled:
            report_mqtt(self.hub, None)
            return
        from service.publishers.mqtt import MqttPublisher

        self.mqtt = MqttPublisher(self.hub, self.config.mqtt, self.store, line_totals).start()
        self._parts.append(_Part("mqtt", self.mqtt.close))

    def _start_rtsp(self) -> None:
        """The RTSP server when ``rtsp.enabled``; when it cannot run, the daemon goes on without it
        (the log and ``/health`` say why: ``outputs.rtsp`` and ``degraded.rtsp``)."""
        cfg = self.config
        self.hub.outputs["hls"] = (
            "on: /api/v1/cameras/{camera}/hls/index.m3u8"
            if cfg.hls.enabled and cfg.http.enabled
            else "off: " + ("http.enabled is false" if not cfg.http.enabled else "hls.enabled is false")
        )
        if not cfg.rtsp.enabled:
            self.hub.outputs["rtsp"] = "off: not enabled (rtsp.enabled, or occupancy serve --rtsp HOST:PORT)"
            log.info("RTSP is off: not enabled (rtsp.enabled in the config, or --rtsp HOST:PORT)")
            return
        from service.publishers.rtsp import RtspPublisher, RtspUnavailable

        host = cfg.rtsp.host or cfg.http.host
        publisher = RtspPublisher(self.hub, cfg.rtsp, host, cfg.http.token)
        try:
            publisher.start()
        except RtspUnavailable as err:
            log.warning("RTSP is off: %s", err)
            self.hub.outputs["rtsp"] = f"off: {err}"
            self.hub.degraded["rtsp"] = str(err)
            return
        self.rtsp = publisher  # it keeps hub.outputs["rtsp"] up to date from here on
        self._parts.append(_Part("rtsp", publisher.close))

    def _start_http(self) -> None:
        try:
            api = importlib.import_module("service.api")
            server_module = importlib.import_module("service.api.server")
        except ModuleNotFoundError as err:
            log.warning("HTTP is enabled but the API is not available here (%s)", err)
            self.hub.degraded["http"] = "not installed"
            return
        app = api.create_app(
            self.hub,
            self.store,
            self.config.http,
            web_root=web_root(),
            jpeg_quality=self.config.video.jpeg_quality,
            hls_config=self.config.hls,
        )
        self.api_server = server_module.ApiServer(app, self.config.http)
        try:
            self.api_server.start()
        except OccupancyError as err:
            if "cannot listen" in str(err):  # the address is taken or not ours: fix --http / http.port
                raise UsageError(str(err)) from None
            raise
        self.http_port = int(self.api_server.port)
        self._parts.append(_Part("http", self.api_server.stop))

    # -- stop ---------------------------------------------------------------------------------
    def stop(self) -> None:
        """Stop everything (idempotent); pending history is committed first. Returns within ~4 s.

        Order: sources and pipeline are told to stop and given ~1.5 s; then the history store
        commits and closes (so a slow network shutdown cannot cost rows); then MQTT (``offline``
        published before it disconnects), Zenoh and HTTP.
        """
        if self._stopped.is_set():
            return
        self._stopped.set()
        deadline = time.monotonic() + STOP_BUDGET_S
        threads_deadline = time.monotonic() + 1.5
        if self.watchdog is not None:
            self.watchdog.stop()
        for adapter in self.adapters.values():  # a child process gets SIGTERM now, joined below
            adapter.request_stop()
        for reader in self.readers:
            reader.stop()
        if self.pipeline is not None:
            self.pipeline.stop(timeout=0.0)
            self.pipeline.join(max(0.0, threads_deadline - time.monotonic()))
        for reader in self.readers:  # a reader blocked in a read returns at its socket timeout
            reader.join(max(0.0, threads_deadline - time.monotonic()))
        order = {"store": 0, "mqtt": 1, "zenoh": 2, "rtsp": 3, "http": 4}  # mqtt: offline said early
        for part in sorted(self._parts, key=lambda p: order.get(p.name, 4)):
            try:
                part.stop()
            except Exception:
                log.exception("stopping %s failed", part.name)
        if time.monotonic() > deadline:
            log.warning("stopping took %.1f s longer than planned", time.monotonic() - deadline)
        log.info("daemon stopped")

    def lingering_threads(self) -> list[str]:
        """Names of the daemon's threads still running after ``stop()`` (blocked in native code)."""
        names = [r._thread.name for r in self.readers if r.alive]
        if self.pipeline is not None:
            names += self.pipeline.alive_threads()
        return names

    @property
    def stopped(self) -> bool:
        return self._stopped.is_set()

    def healthy(self, *, max_count_age_s: float = HEALTHY_COUNT_AGE_S) -> bool:
        """True while the pipeline's threads run and every streaming camera got a count lately.

        The systemd watchdog pings only while this holds, so a wedged detector gets restarted.
        """
        if self.pipeline is None or self.stopped:
            return False
        expected = len(self.pipeline.workers) + len(self.pipeline.outputs)
        if len(self.pipeline.alive_threads()) < expected:
            return False
        now = time.time()
        for cam in self.hub.cameras():
            latest = cam.counts.latest
            if cam.state is CameraState.STREAMING and (
                latest is None or now - latest.timestamp > max_count_age_s
            ):
                return False
        return True

    def status_line(self) -> str:
        """One line for ``sd_notify`` ``STATUS=``: cameras, the Zenoh link, degraded parts."""
        parts = [f"serving {len(self.cameras)} camera(s)"]
        link = self.hub.zenoh_link
        if link is not None:
            parts.append(
                f"zenoh {'up' if link.up else 'down'} ({link.routers} router(s), {link.peers} peer(s))"
            )
        degraded = dict(self.hub.degraded)
        if degraded:
            parts.append("degraded: " + "; ".join(f"{part}: {why}" for part, why in sorted(degraded.items())))
        return ", ".join(parts)

    def __enter__(self) -> Daemon:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def run_until_signal(daemon: Daemon, *, on_started: Any = None) -> int:
    """Start ``daemon``, wait for SIGTERM or SIGINT, stop it, and return the exit code (0). SIGHUP
    reloads the weights files (``Daemon.reload_weights``)."""
    wake = threading.Event()
    received: list[int] = []

    def handler(signum: int, _frame: FrameType | None) -> None:
        received.append(signum)
        wake.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    previous[signal.SIGHUP] = signal.signal(signal.SIGHUP, lambda _s, _f: daemon.reload_weights())
    notifier = SystemdNotifier(daemon.healthy)
    try:
        daemon.start()
        notifier.start(status=f"serving {len(daemon.cameras)} camera(s)")
        if on_started is not None:
            on_started(daemon)
        while not wake.wait(1.0):
            notifier.status(daemon.status_line())  # degraded parts, the Zenoh link: sent when changed
        log.info("signal %s: stopping", signal.Signals(received[0]).name if received else "?")
    finally:
        notifier.stop()
        daemon.stop()
        for sig, old in previous.items():
            signal.signal(sig, old)
    return 0


def exit_if_lingering(daemon: Daemon, code: int, *, last_line: str = "") -> int:
    """After ``stop()``: if a thread is still inside native code (a long detector pass, a blocked
    read), end the process now with ``code`` rather than let interpreter shutdown abort under it
    (``last_line``, when given, is the last thing written to stderr). History is already committed
    at this point. Returns ``code`` when nothing lingers."""
    lingering = daemon.lingering_threads()
    if not lingering:
        return code
    log.warning("exiting with threads still busy: %s", ", ".join(lingering))
    logging.shutdown()
    if last_line:
        print(last_line, file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
