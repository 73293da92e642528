"""A real RTSP test camera: GStreamer's RTSP server serving live H.264 on 127.0.0.1.

Run with the system interpreter (``gi`` is not in the venv)::

    /usr/bin/python3 tests/support/rtsp_camera.py --port 8554 --path /cam --size 320x240 --fps 15

It prints ``READY rtsp://127.0.0.1:PORT/PATH`` on stdout once it serves, and runs until killed.
``RtspCamera`` (importable from the venv) starts, kills, freezes and restarts it as a subprocess.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

SYSTEM_PYTHON = "/usr/bin/python3"


def serve(
    port: int, path: str, width: int, height: int, fps: int, user: str | None, password: str | None
) -> None:
    import gi

    gi.require_version("Gst", "1.0")
    gi.require_version("GstRtspServer", "1.0")
    from gi.repository import GLib, Gst, GstRtspServer

    Gst.init(None)
    server = GstRtspServer.RTSPServer()
    server.set_address("127.0.0.1")
    server.set_service(str(port))
    factory = GstRtspServer.RTSPMediaFactory()
    factory.set_launch(
        f"( videotestsrc is-live=true pattern=ball ! video/x-raw,width={width},height={height},framerate={fps}/1 "
        f"! timeoverlay ! x264enc tune=zerolatency speed-preset=ultrafast key-int-max={fps} bframes=0 "
        f"! rtph264pay name=pay0 pt=96 config-interval=1 )"
    )
    factory.set_shared(True)
    if user is not None:
        auth = GstRtspServer.RTSPAuth()
        token = GstRtspServer.RTSPToken()
        token.set_string("media.factory.role", user)
        auth.add_basic(GstRtspServer.RTSPAuth.make_basic(user, password or ""), token)
        server.set_auth(auth)
        permissions = GstRtspServer.RTSPPermissions()
        permissions.add_permission_for_role(user, "media.factory.access", True)
        permissions.add_permission_for_role(user, "media.factory.construct", True)
        factory.set_permissions(permissions)
    server.get_mount_points().add_factory(path, factory)
    if server.attach(None) == 0:
        print("FAILED to bind", flush=True)
        sys.exit(1)
    print(f"READY rtsp://127.0.0.1:{port}{path}", flush=True)
    GLib.MainLoop().run()


class RtspCamera:
    """The test camera as a subprocess: ``start()``, ``kill()`` (SIGKILL), ``freeze()``/``thaw()``."""

    def __init__(
        self,
        port: int,
        *,
        path: str = "/cam",
        size: tuple[int, int] = (320, 240),
        fps: int = 15,
        user: str | None = None,
        password: str | None = None,
    ) -> None:
        self.port, self.path, self.size, self.fps = port, path, size, fps
        self.user, self.password = user, password
        self.proc: subprocess.Popen[str] | None = None

    @property
    def url(self) -> str:
        cred = f"{self.user}:{self.password}@" if self.user is not None else ""
        return f"rtsp://{cred}127.0.0.1:{self.port}{self.path}"

    @staticmethod
    def available() -> bool:
        if not os.path.exists(SYSTEM_PYTHON):
            return False
        probe = (
            "import gi; gi.require_version('Gst', '1.0'); gi.require_version('GstRtspServer', '1.0'); "
            "from gi.repository import Gst, GstRtspServer; Gst.init(None); "
            "assert Gst.ElementFactory.find('x264enc') and Gst.ElementFactory.find('rtph264pay')"
        )
        return subprocess.run([SYSTEM_PYTHON, "-c", probe], capture_output=True, timeout=30).returncode == 0

    def start(self, timeout: float = 15.0) -> RtspCamera:
        cmd = [
            SYSTEM_PYTHON,
            str(Path(__file__).resolve()),
            "--port",
            str(self.port),
            "--path",
            self.path,
            "--size",
            f"{self.size[0]}x{self.size[1]}",
            "--fps",
            str(self.fps),
        ]
        if self.user is not None:
            cmd += ["--user", self.user, "--password", self.password or ""]
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env
        )
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout
        line = ""
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if line.startswith("READY") or not line:
                break
        if not line.startswith("READY"):
            self.kill()
            raise RuntimeError(f"RTSP test camera did not start: {line!r}")
        return self

    def kill(self) -> None:
        """SIGKILL and reap (no zombie left behind)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.kill()
        if self.proc is not None:
            self.proc.wait(10)
            if self.proc.stdout is not None:
                self.proc.stdout.close()
        self.proc = None

    def freeze(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGSTOP)

    def thaw(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGCONT)

    def __enter__(self) -> RtspCamera:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.kill()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--path", default="/cam")
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--fps", type=int, default=15)
    parser.add_argument("--user")
    parser.add_argument("--password")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    serve(args.port, args.path, width, height, args.fps, args.user, args.password)


if __name__ == "__main__":
    main()
