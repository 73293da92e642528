"""The RTSP server process: GStreamer's gst-rtsp-server fed the daemon's own H.264 access units.

Run by :class:`service.publishers.rtsp.RtspPublisher` with an interpreter that has GStreamer's Python
bindings (Debian: ``python3-gi gir1.2-gst-rtsp-server-1.0 gstreamer1.0-plugins-good``), which the
daemon's virtual environment need not have; so this file imports nothing but the standard library
and ``gi``, and runs as a script (``python3 -I -P rtsp_sidecar.py ...``)::

    rtsp_sidecar.py --host 127.0.0.1 --port 8554 --camera cam0 --camera cam1 [--user occupancy]

The password (the HTTP token) comes in ``OCCUPANCY_RTSP_PASSWORD``; when it is set every request needs
RTSP basic auth with ``--user`` and that password.

stdin, binary, repeated: a 7-byte header ``struct ">BHI"`` (flags: bit 0 keyframe; the camera's index
in the ``--camera`` order; the length) and that many bytes: one Annex-B access unit, SPS/PPS before
each keyframe. No second encode: each access unit is wrapped in one ``GstBuffer`` (once, whatever the
number of clients) and pushed into every client's ``appsrc``.

stdout, text lines: ``READY <port>`` once it serves, ``ERROR <reason>`` when it cannot, and
``WATCH <index> <clients>`` whenever a camera's client count changes (the daemon sends a camera's
access units only while it has clients).

Each client gets its own media (``appsrc ! rtph264pay``, no shared pipeline), so a client joining
late starts at the next keyframe, and a client whose ``appsrc`` backs up (it reads slowly) skips to
the next keyframe instead of growing a queue. Buffers are timestamped on arrival (``do-timestamp``),
so a camera restart (its pts starting again) or a resolution change (new SPS/PPS in the stream) goes
on in the same session. TCP (interleaved) and UDP transports are both offered.
"""

from __future__ import annotations

import argparse
import os
import struct
import sys
import threading
from typing import Any

HEADER = struct.Struct(">BHI")
FLAG_KEYFRAME = 0x01
PASSWORD_ENV = "OCCUPANCY_RTSP_PASSWORD"
MAX_QUEUED_BYTES = 4 << 20
"""A client's appsrc holding more than this skips to the next keyframe (a slow reader)."""
LAUNCH = (
    "( appsrc name=src is-live=true do-timestamp=true format=time min-latency=0 "
    'caps="video/x-h264,stream-format=byte-stream,alignment=au" '
    "! rtph264pay name=pay0 pt=96 config-interval=-1 )"
)
ROLE = "viewer"


def say(line: str) -> None:
    """One protocol line on stdout."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


class Outlet:
    """One client's ``appsrc``: it starts at a keyframe and skips to one when it falls behind."""

    def __init__(self, appsrc: Any) -> None:
        self.appsrc = appsrc
        self.waiting_for_keyframe = True


class CameraMount:
    """The clients of one camera (``rtsp://.../{camera}``); ``push`` runs on the stdin thread."""

    def __init__(self, index: int, camera: str, gst: Any) -> None:
        self.index, self.camera, self._gst = index, camera, gst
        self._lock = threading.Lock()
        self._outlets: tuple[Outlet, ...] = ()

    def on_media_configure(self, _factory: Any, media: Any) -> None:
        """A client's new media (GLib thread): register its appsrc until the media is unprepared."""
        appsrc = media.get_element().get_by_name("src")
        outlet = Outlet(appsrc)
        media.connect("unprepared", lambda _media: self._remove(outlet))
        with self._lock:
            self._outlets = (*self._outlets, outlet)
            count = len(self._outlets)
        say(f"WATCH {self.index} {count}")

    def _remove(self, outlet: Outlet) -> None:
        with self._lock:
            if outlet not in self._outlets:
                return
            self._outlets = tuple(o for o in self._outlets if o is not outlet)
            count = len(self._outlets)
        say(f"WATCH {self.index} {count}")

    def push(self, data: bytes, keyframe: bool) -> None:
        """Give one access unit to every client that can take it."""
        outlets = self._outlets
        if not outlets:
            return
        gst = self._gst
        buffer = None
        for outlet in outlets:
            src = outlet.appsrc
            if outlet.waiting_for_keyframe and not keyframe:
                continue
            if src.get_property("current-level-bytes") > MAX_QUEUED_BYTES:
                outlet.waiting_for_keyframe = True
                continue
            outlet.waiting_for_keyframe = False
            if buffer is None:
                buffer = gst.Buffer.new_wrapped(data)
            result = src.emit("push-buffer", buffer)
            if result not in (gst.FlowReturn.OK, gst.FlowReturn.FLUSHING):
                self._remove(outlet)


def read_exact(stream: Any, size: int) -> bytes | None:
    """``size`` bytes from ``stream``; ``None`` at the end of input."""
    chunks, left = [], size
    while left:
        chunk = stream.read(left)
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def feed(mounts: list[CameraMount], stream: Any, on_end: Any) -> None:
    """Read access units from ``stream`` until it ends, then call ``on_end``."""
    try:
        while (header := read_exact(stream, HEADER.size)) is not None:
            flags, index, length = HEADER.unpack(header)
            data = read_exact(stream, length)
            if data is None:
                break
            if index < len(mounts):
                mounts[index].push(data, bool(flags & FLAG_KEYFRAME))
    finally:
        on_end()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="RTSP server fed H.264 access units on stdin")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8554)
    parser.add_argument("--camera", action="append", default=[], help="camera id; repeat, in index order")
    parser.add_argument("--user", default="occupancy")
    args = parser.parse_args(argv)
    try:
        import gi

        gi.require_version("Gst", "1.0")
        gi.require_version("GstRtsp", "1.0")
        gi.require_version("GstRtspServer", "1.0")
        from gi.repository import GLib, Gst, GstRtsp, GstRtspServer
    except (ImportError, ValueError) as err:
        say(f"ERROR GStreamer RTSP server bindings missing for {sys.executable} ({err})")
        return 3
    Gst.init(None)
    missing = [name for name in ("appsrc", "rtph264pay") if Gst.ElementFactory.find(name) is None]
    if missing:
        say(f"ERROR GStreamer elements missing: {', '.join(missing)} (gstreamer1.0-plugins-base/-good)")
        return 3

    server = GstRtspServer.RTSPServer()
    server.set_address(args.host)
    server.set_service(str(args.port))
    password = os.environ.get(PASSWORD_ENV, "")
    permissions = None
    if password:
        auth = GstRtspServer.RTSPAuth()
        token = GstRtspServer.RTSPToken()
        token.set_string("media.factory.role", ROLE)
        auth.add_basic(GstRtspServer.RTSPAuth.make_basic(args.user, password), token)
        server.set_auth(auth)
        permissions = GstRtspServer.RTSPPermissions()
        permissions.add_permission_for_role(ROLE, "media.factory.access", True)
        permissions.add_permission_for_role(ROLE, "media.factory.construct", True)
    mounts = []
    points = server.get_mount_points()
    for index, camera in enumerate(args.camera):
        mount = CameraMount(index, camera, Gst)
        factory = GstRtspServer.RTSPMediaFactory()
        factory.set_launch(LAUNCH)
        factory.set_shared(False)  # a pipeline per client: each starts at its own first keyframe
        factory.set_protocols(GstRtsp.RTSPLowerTrans.TCP | GstRtsp.RTSPLowerTrans.UDP)
        if permissions is not None:
            factory.set_permissions(permissions)
        factory.connect("media-configure", mount.on_media_configure)
        points.add_factory(f"/{camera}", factory)
        mounts.append(mount)
    if server.attach(None) == 0:
        say(f"ERROR cannot listen on {args.host}:{args.port} (in use, or not an address of this host)")
        return 4
    loop = GLib.MainLoop()
    say(f"READY {server.get_bound_port()}")
    stdin = sys.stdin.buffer
    threading.Thread(
        target=feed, args=(mounts, stdin, lambda: GLib.idle_add(loop.quit)), name="rtsp-feed", daemon=True
    ).start()
    loop.run()  # until stdin ends: the daemon stopped (or died)
    return 0


if __name__ == "__main__":
    sys.exit(main())
