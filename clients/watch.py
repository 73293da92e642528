"""``occupancy watch``: live people counts in the terminal, over HTTP/WebSocket or Zenoh.

One line per camera, redrawn in place on a terminal (plain lines when stdout is not a TTY);
``--json`` prints one JSON object per update per line; ``--record FILE.mp4`` also saves the annotated
stream of one camera without re-encoding. Exit 0 when done (``--duration`` or Ctrl-C), 2 for bad
arguments or an unknown camera or a refused token (one line on stderr), 1 when the daemon cannot be
reached.

This module is part of ``clients`` and imports nothing from ``service``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from clients.backoff import Backoff

if TYPE_CHECKING:
    from clients.http_client import OccupancyClient
    from clients.results import Event
    from clients.zenoh_client import ZenohOccupancyClient

DEFAULT_HTTP = "http://127.0.0.1:8080"
PROG = "occupancy watch"


class WatchError(Exception):
    """A failure ``run`` reports in one line; ``code`` is the exit status (2 usage, 1 failure)."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


def add_arguments(parser: argparse.ArgumentParser) -> None:
    link = parser.add_argument_group("where to read from (one of)")
    link.add_argument("--http", metavar="URL", help=f"the daemon's HTTP address (default {DEFAULT_HTTP})")
    link.add_argument(
        "--zenoh",
        metavar="ENDPOINT",
        action="append",
        help="a Zenoh router or the daemon's listen endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    parser.add_argument("--prefix", default="occupancy", help="Zenoh key prefix (default occupancy)")
    parser.add_argument("--camera", metavar="ID", action="append", help="only this camera (repeatable)")
    parser.add_argument("--token", help="API token (HTTP); OCCUPANCY_TOKEN is not read by the client")
    parser.add_argument("--json", action="store_true", help="one JSON object per update per line")
    parser.add_argument(
        "--record", metavar="FILE.mp4", type=Path, help="save one camera's annotated stream (no re-encoding)"
    )
    parser.add_argument("--duration", metavar="S", type=float, help="stop after S seconds (default: Ctrl-C)")


@dataclass(frozen=True, slots=True)
class Plan:
    """Checked arguments."""

    http: str | None
    zenoh: list[str]
    prefix: str
    cameras: list[str]
    token: str | None
    json: bool
    record: Path | None
    duration: float | None


def check_args(args: argparse.Namespace) -> Plan:
    """Validate the arguments; :class:`WatchError` (exit 2) says what is wrong."""
    zenoh = list(args.zenoh or [])
    if args.http and zenoh:
        raise WatchError("--http and --zenoh exclude each other: pick one")
    http = None if zenoh else (args.http or DEFAULT_HTTP)
    if http is not None:
        parts = urlsplit(http)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise WatchError(f"--http {http!r}: expected a URL like http://127.0.0.1:8080")
        try:
            parts.port  # noqa: B018 (raises for a bad port)
        except ValueError:
            raise WatchError(f"--http {http!r}: the port is not a number in 0-65535") from None
    for endpoint in zenoh:
        proto, _, address = endpoint.partition("/")
        if proto not in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream") or not address:
            raise WatchError(f"--zenoh {endpoint!r}: expected an endpoint like tcp/127.0.0.1:7447")
    cameras = list(dict.fromkeys(args.camera or []))
    for cam in cameras:
        if not cam or any(not (c.isalnum() or c in "-_") for c in cam) or len(cam) > 64:
            raise WatchError(f"--camera {cam!r}: ids are 1-64 letters, digits, '-' or '_'")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise WatchError(f"--duration {args.duration}: must be a positive number of seconds")
    if args.token is not None and not args.token.strip():
        raise WatchError("--token is empty")
    record: Path | None = args.record
    if record is not None:
        if record.suffix.lower() not in (".mp4", ".m4v"):
            raise WatchError(f"--record {str(record)!r}: the file name must end in .mp4")
        if not record.parent.is_dir():
            raise WatchError(f"--record {str(record)!r}: folder {str(record.parent)!r} does not exist")
        if record.is_dir():
            raise WatchError(f"--record {str(record)!r} is a folder")
        if len(cameras) > 1:
            raise WatchError("--record saves one camera: give --camera once")
    if not args.prefix or any(c in args.prefix for c in "*$?#") or args.prefix.strip("/") != args.prefix:
        raise WatchError(f"--prefix {args.prefix!r}: a plain key without wildcards or edge '/'")
    return Plan(http, zenoh, args.prefix, cameras, args.token, args.json, record, args.duration)


# -- feeds: threads that put events on one queue -------------------------------------------------
Item = tuple[str, Any]
"""``("event", Event)``, ``("offline", camera)``, ``("fatal", WatchError)``, ``("recorded", text)``."""


class Feeds:
    """Background readers and their shared stop flag; ``close()`` ends them all."""

    def __init__(self) -> None:
        self.items: queue.Queue[Item] = queue.Queue(maxsize=10_000)
        self.stop = threading.Event()
        self._closers: list[Callable[[], None]] = []
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()

    def put(self, item: Item) -> None:
        with contextlib.suppress(queue.Full):  # the terminal cannot keep up: the next update supersedes it
            self.items.put_nowait(item)

    def on_close(self, closer: Callable[[], None]) -> Callable[[], None]:
        with self._lock:
            self._closers.append(closer)
        return closer

    def forget(self, closer: Callable[[], None]) -> None:
        with self._lock:
            if closer in self._closers:
                self._closers.remove(closer)

    def spawn(self, name: str, target: Callable[[], None]) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(thread)
        thread.start()

    def close(self, timeout: float = 3.0) -> None:
        self.stop.set()
        with self._lock:
            closers, self._closers = self._closers, []
        for closer in closers:
            with contextlib.suppress(Exception):
                closer()
        deadline = time.monotonic() + timeout
        for thread in self._threads:
            thread.join(max(0.0, deadline - time.monotonic()))


def _http_events(feeds: Feeds, client: OccupancyClient, camera: str) -> None:
    from clients.results import ClientError

    delays = Backoff(0.5, 5.0, jitter=0.2)
    while not feeds.stop.is_set():
        try:
            stream = client.events(camera, detections=False)
        except ClientError:
            feeds.put(("offline", camera))
            feeds.stop.wait(next(delays))
            continue
        closer = feeds.on_close(stream.close)
        try:
            for event in stream:
                feeds.put(("event", event))
                delays.reset()
        except ClientError as err:
            if err.unauthorized:
                feeds.put(("fatal", WatchError("the daemon refused the token: pass --token (or a new one)")))
                return
            if err.status == 4404:
                feeds.put(("fatal", WatchError(f"unknown camera {camera!r}")))
                return
        finally:
            feeds.forget(closer)
            stream.close()
        if not feeds.stop.is_set():
            feeds.put(("offline", camera))
            feeds.stop.wait(next(delays))


def _http_record(feeds: Feeds, client: OccupancyClient, camera: str, path: Path) -> None:
    from clients.record import Fmp4Recorder
    from clients.results import ClientError

    recorder = Fmp4Recorder(path)
    note = ""
    try:
        stream = client.video(camera)
        closer = feeds.on_close(stream.close)
        for segment in stream:
            if not recorder.write(segment):
                note = " (stopped: the stream restarted with new parameters)"
                break
            if feeds.stop.is_set():
                break
        feeds.forget(closer)
        stream.close()
    except ClientError as err:
        note = f" (ended: {err})"
    finally:
        recorder.close()
    feeds.put(
        ("recorded", f"recorded {recorder.fragments} fragments, {recorder.bytes} bytes to {path}{note}")
    )


def _zenoh_record(feeds: Feeds, client: ZenohOccupancyClient, camera: str, path: Path) -> None:
    from clients.record import AnnexBRecorder

    recorder = AnnexBRecorder(path)
    note = ""
    subscription = client.video_samples(camera, idle_timeout=0.5)
    try:
        while not feeds.stop.is_set():
            for sample in subscription:
                recorder.write(sample)
                if feeds.stop.is_set():
                    break
    except ValueError as err:
        note = f" (stopped: {err})"
    finally:
        subscription.close()
        recorder.close()
    lost = f", {subscription.dropped} dropped" if subscription.dropped else ""
    feeds.put(
        ("recorded", f"recorded {recorder.samples} samples{lost}, {recorder.bytes} bytes to {path}{note}")
    )


def _start_http(plan: Plan, feeds: Feeds) -> list[str]:
    from clients.http_client import OccupancyClient
    from clients.results import ClientError

    assert plan.http is not None
    client = OccupancyClient(plan.http, plan.token)
    feeds.on_close(client.close)
    try:
        known = [c.id for c in client.cameras()]
    except ClientError as err:
        if err.unauthorized:
            raise WatchError(
                f"{plan.http} needs a token: pass --token" if not plan.token else "the daemon refused --token"
            ) from None
        raise WatchError(f"cannot list cameras at {plan.http}: {err}", code=1) from None
    cameras = plan.cameras or known
    unknown = [c for c in cameras if c not in known]
    if unknown:
        raise WatchError(f"unknown camera {unknown[0]!r} (the daemon has {', '.join(known) or 'none'})")
    record_camera = _record_camera(plan, cameras)
    for cam in cameras:
        feeds.spawn(f"watch-events-{cam}", lambda cam=cam: _http_events(feeds, client, cam))  # type: ignore[misc]
    if plan.record is not None and record_camera is not None:
        path = plan.record
        feeds.spawn("watch-record", lambda: _http_record(feeds, client, record_camera, path))
    return cameras


def _start_zenoh(plan: Plan, feeds: Feeds) -> list[str]:
    from clients.results import ClientError
    from clients.zenoh_client import ZenohOccupancyClient

    try:
        client = ZenohOccupancyClient(plan.zenoh, prefix=plan.prefix)
    except (ClientError, ValueError) as err:
        raise WatchError(f"--zenoh: {err}", code=1) from None
    feeds.on_close(client.close)
    wanted = set(plan.cameras)

    def on_event(event: Event) -> None:
        if not wanted or event.camera in wanted:
            feeds.put(("event", event))

    feeds.on_close(client.subscribe_counts(on_event).close)
    feeds.on_close(client.subscribe_status(on_event).close)
    try:
        latest = client.latest_counts()
    except ClientError:
        latest = []
    from clients.results import CountEvent

    for count in latest:
        if count.count is not None and (not wanted or count.camera in wanted):
            on_event(
                CountEvent(count.camera, count.count, count.smoothed or 0.0, count.timestamp, count.frame)
            )
    cameras = plan.cameras or [c.camera for c in latest]
    record_camera = _record_camera(plan, cameras)
    if plan.record is not None and record_camera is not None:
        path = plan.record
        feeds.spawn("watch-record", lambda: _zenoh_record(feeds, client, record_camera, path))
    return cameras


def _record_camera(plan: Plan, cameras: list[str]) -> str | None:
    if plan.record is None:
        return None
    if len(cameras) != 1:
        found = ", ".join(cameras) or "none found"
        raise WatchError(f"--record saves one camera: pick it with --camera ({found})")
    return cameras[0]


def run(args: argparse.Namespace) -> int:
    from clients.terminal import Board, JsonView, LineView, TtyView, View

    try:
        plan = check_args(args)
    except WatchError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return err.code
    out = sys.stdout
    feeds = Feeds()
    try:
        cameras = _start_http(plan, feeds) if plan.http else _start_zenoh(plan, feeds)
    except WatchError as err:
        feeds.close()
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return err.code
    board = Board(cameras)
    view: View = JsonView(out) if plan.json else TtyView(out) if out.isatty() else LineView(out)
    deadline = time.monotonic() + plan.duration if plan.duration else math.inf
    recording = plan.record is not None
    code = 0
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            try:
                kind, value = feeds.items.get(timeout=min(0.1, remaining))
            except queue.Empty:
                if isinstance(view, TtyView):
                    view.tick(board)
                continue
            if kind == "event":
                view.update(board, board.apply(value))
            elif kind == "offline":
                if board.rows.get(value) is None or board.rows[value].state != "offline":
                    view.update(board, board.set_state(value, "offline"))
            elif kind == "fatal":
                print(f"{PROG}: error: {value}", file=sys.stderr)
                code = value.code
                break
            elif kind == "recorded":
                print(f"{PROG}: {value}", file=sys.stderr)
                recording = False
    except KeyboardInterrupt:
        pass
    finally:
        feeds.close()
        view.finish(board)
    while recording:  # the recorder's summary comes once its file is closed
        try:
            kind, value = feeds.items.get(timeout=2.0)
        except queue.Empty:
            break
        if kind == "recorded":
            print(f"{PROG}: {value}", file=sys.stderr)
            recording = False
    return code
