"""RTSP output: each camera's annotated H.264 at ``rtsp://HOST:PORT/{camera}``.

The RTSP server is GStreamer's gst-rtsp-server in a child process (:mod:`service.publishers.rtsp_sidecar`)
run by an interpreter that has GStreamer's Python bindings (``rtsp.python``, Debian's ``python3-gi``),
so the daemon's own environment needs neither PyGObject nor a C build. The encoder's access units go
to it unchanged over its stdin (no second encode), only for cameras that have RTSP clients (the
process says when a camera's client count changes).

On the frame path a hub listener appends to one bounded deque and returns; a writer thread drains it
into the pipe. When the process cannot keep up the deque drops its oldest entries and every camera
skips to its next keyframe, so the encoder never waits for an RTSP client.
"""

from __future__ import annotations

import contextlib
import logging
import os
import struct
import subprocess
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path

from pydantic import SecretStr

from service.config.model import RtspConfig
from service.errors import OccupancyError
from service.hub import Hub, Unsubscribe
from service.types import VideoSample

log = logging.getLogger(__name__)

SIDECAR = Path(__file__).with_name("rtsp_sidecar.py")
PASSWORD_ENV = "OCCUPANCY_RTSP_PASSWORD"
"""Where the child reads the password (the environment, never its command line)."""
HEADER = struct.Struct(">BHI")
"""Before each access unit: flags (bit 0 keyframe), the camera's index, the length (see the sidecar)."""
FLAG_KEYFRAME = 0x01
QUEUE_SAMPLES = 256
"""Access units waiting for the pipe, all cameras together (about 8 s of one 30 fps camera)."""
START_TIMEOUT_S = 20.0


class RtspUnavailable(OccupancyError):
    """The RTSP server cannot run here (no GStreamer bindings, the port taken); the daemon goes on."""


class RtspPublisher:
    """The RTSP server process and what feeds it; ``start()`` raises :class:`RtspUnavailable`.

    When the process dies later it is started again (after 1 s, doubling to 30 s) on the same port;
    meanwhile ``hub.degraded["rtsp"]`` and ``hub.outputs["rtsp"]`` say so.
    """

    def __init__(
        self,
        hub: Hub,
        config: RtspConfig,
        host: str,
        token: SecretStr | None,
        *,
        restart_min_s: float = 1.0,
        restart_max_s: float = 30.0,
    ) -> None:
        self.hub, self.config, self.host, self.token = hub, config, host, token
        self.restart_min_s, self.restart_max_s = restart_min_s, restart_max_s
        self.cameras = hub.ids()
        self.port: int | None = None
        self.dropped = 0
        """Access units dropped because the pipe was full (every camera then skips to a keyframe)."""
        self.sent = 0
        self.restarts = 0
        """Times the server process was started again after it died."""
        self.watchers: dict[str, int] = dict.fromkeys(self.cameras, 0)
        """RTSP clients per camera, as the server process last reported."""
        self._queue: deque[tuple[int, VideoSample]] = deque(maxlen=QUEUE_SAMPLES)
        self._wake = threading.Event()
        self._need_keyframe = [True] * len(self.cameras)
        self._subscriptions: dict[int, Unsubscribe] = {}
        self._lock = threading.Lock()
        self._proc: subprocess.Popen[bytes] | None = None
        self._writer: threading.Thread | None = None
        self._supervisor: threading.Thread | None = None
        self._closing = threading.Event()

    # -- life cycle
    def start(self) -> RtspPublisher:
        """Start the server process and wait until it serves (at most ``START_TIMEOUT_S``)."""
        self._proc, self.port = self._spawn(self.config.port)
        self._writer = threading.Thread(target=self._write_loop, name="rtsp-write", daemon=True)
        self._supervisor = threading.Thread(target=self._supervise, name="rtsp-supervise", daemon=True)
        self._writer.start()
        self._supervisor.start()
        self.hub.outputs["rtsp"] = "on: " + self.url("{camera}")
        log.info("RTSP: serving %d camera(s) at %s", len(self.cameras), self.url("{camera}"))
        return self

    def _spawn(self, port: int) -> tuple[subprocess.Popen[bytes], int]:
        cfg = self.config
        if not os.path.exists(cfg.python):
            raise RtspUnavailable(f"{cfg.python} not found (rtsp.python: an interpreter with python3-gi)")
        cmd = [cfg.python, "-I", "-P", str(SIDECAR), "--host", self.host, "--port", str(port)]
        cmd += ["--user", cfg.user]
        for camera in self.cameras:
            cmd += ["--camera", camera]
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
        env.pop(PASSWORD_ENV, None)
        if self.token is not None:
            env[PASSWORD_ENV] = self.token.get_secret_value()
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, bufsize=0)
        except OSError as err:
            raise RtspUnavailable(f"cannot run {cfg.python}: {err}") from None
        out = proc.stdout
        assert out is not None
        first: list[bytes] = []
        reader = threading.Thread(target=lambda: first.append(out.readline()), daemon=True)
        reader.start()
        reader.join(START_TIMEOUT_S)
        line = first[0].decode(errors="replace").strip() if first else ""
        if not line.startswith("READY "):
            _end(proc, kill_first=True)
            reason = line.removeprefix("ERROR ").strip()
            raise RtspUnavailable(reason or f"the RTSP server process did not start (exit {proc.returncode})")
        return proc, int(line.split()[1])

    @property
    def pid(self) -> int | None:
        """The RTSP server process's id while it runs."""
        proc = self._proc
        return proc.pid if proc is not None and proc.poll() is None else None

    def url(self, camera: str) -> str:
        """``rtsp://HOST:PORT/{camera}`` (``HOST`` as bound; a wildcard address shows as it is)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"rtsp://{host}:{self.port}/{camera}"

    def close(self) -> None:
        """Stop feeding and end the server process (its stdin closes; SIGKILL after 1.5 s)."""
        self._closing.set()
        self._drop_subscriptions()
        self._wake.set()
        writer_stuck = False
        if self._writer is not None:
            self._writer.join(0.5)
            writer_stuck = self._writer.is_alive()  # blocked writing to a process that reads no more
        if self._proc is not None:
            _end(self._proc, kill_first=writer_stuck)
        if self._supervisor is not None:
            self._supervisor.join(1.0)

    def _drop_subscriptions(self) -> None:
        with self._lock:
            for unsubscribe in self._subscriptions.values():
                unsubscribe()
            self._subscriptions.clear()
        self.watchers = dict.fromkeys(self.cameras, 0)

    # -- the frame path (the encoder's thread): append and return
    def _listener(self, index: int) -> Callable[[VideoSample], None]:
        def offer(sample: VideoSample) -> None:
            if len(self._queue) == QUEUE_SAMPLES:
                self.dropped += 1
                self._need_keyframe = [True] * len(self.cameras)
            self._queue.append((index, sample))
            self._wake.set()

        return offer

    # -- threads
    def _write_loop(self) -> None:
        while not self._closing.is_set():
            self._wake.wait()
            self._wake.clear()
            while self._queue and not self._closing.is_set():
                index, sample = self._queue.popleft()
                if self._need_keyframe[index]:
                    if not sample.keyframe:
                        continue
                    self._need_keyframe[index] = False
                proc = self._proc
                if proc is None or proc.stdin is None:
                    continue
                flags = FLAG_KEYFRAME if sample.keyframe else 0
                try:
                    _write_all(proc.stdin.fileno(), HEADER.pack(flags, index, len(sample.data)), sample.data)
                except (OSError, ValueError):  # the process has gone: the supervisor starts another
                    self._need_keyframe = [True] * len(self.cameras)
                    continue
                self.sent += 1

    def _supervise(self) -> None:
        """Read the process's reports; when it dies, start it again with backoff."""
        while True:
            proc = self._proc
            assert proc is not None and proc.stdout is not None
            for raw in proc.stdout:
                parts = raw.decode(errors="replace").split()
                if len(parts) == 3 and parts[0] == "WATCH":
                    self._watch(int(parts[1]), int(parts[2]))
            if self._closing.is_set():
                return
            reason = f"the RTSP server process exited (code {proc.wait()})"
            log.error("RTSP: %s; starting it again", reason)
            self._drop_subscriptions()
            _end(proc, kill_first=True)
            self.hub.degraded["rtsp"] = reason
            self.hub.outputs["rtsp"] = f"off: {reason}; restarting"
            delay = self.restart_min_s
            while True:
                if self._closing.wait(delay):
                    return
                try:
                    self._proc, _ = self._spawn(self.port or self.config.port)
                    break
                except RtspUnavailable as err:
                    log.warning("RTSP: restart failed (%s); next try in %.0f s", err, delay)
                    delay = min(self.restart_max_s, delay * 2)
            self.restarts += 1
            self.hub.degraded.pop("rtsp", None)
            self.hub.outputs["rtsp"] = "on: " + self.url("{camera}")
            log.info("RTSP: serving again at %s", self.url("{camera}"))

    def _watch(self, index: int, clients: int) -> None:
        """Send camera ``index`` while it has clients (from its next keyframe)."""
        if not 0 <= index < len(self.cameras):
            return
        camera = self.cameras[index]
        self.watchers[camera] = clients
        with self._lock:
            if self._closing.is_set():
                return
            if clients > 0 and index not in self._subscriptions:
                cam = self.hub.get(camera)
                if cam is not None:
                    self._need_keyframe[index] = True
                    self._subscriptions[index] = cam.video.subscribe(self._listener(index))
            elif clients == 0 and index in self._subscriptions:
                self._subscriptions.pop(index)()


def _end(proc: subprocess.Popen[bytes], *, kill_first: bool = False) -> None:
    """End ``proc``: close its stdin (it quits at the end of input), SIGKILL after 1.5 s; reap it."""
    if kill_first and proc.poll() is None:
        proc.kill()
    if proc.stdin is not None:
        with contextlib.suppress(OSError):
            proc.stdin.close()
    try:
        proc.wait(1.5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(2.0)
    if proc.stdout is not None:
        with contextlib.suppress(OSError):
            proc.stdout.close()


def _write_all(fd: int, header: bytes, data: bytes) -> None:
    """``header`` then ``data`` into ``fd`` in one ``writev`` where the pipe takes it (no joined copy)."""
    written = os.writev(fd, [header, data])
    total = len(header) + len(data)
    while written < total:
        if written < len(header):
            written += os.writev(fd, [header[written:], data])
        else:
            view = memoryview(data)[written - len(header) :]
            written += os.write(fd, view)
