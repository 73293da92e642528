"""``occupancy serve`` as a real process: SIGTERM, SIGKILL, bad config, credentials, absent camera."""

from __future__ import annotations

import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))

import daemon_media as dm
from polling import wait_until

REPO = Path(__file__).resolve().parents[2]
SECRET = "Hx7-very-secret"


@pytest.fixture(scope="module")
def media(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return dm.clip_and_weights(tmp_path_factory.mktemp("serve"), frames=30)


class Served:
    """``python -m service serve ...`` with its output collected; ``url`` once it serves."""

    def __init__(self, args: list[str], tmp_path: Path, env: dict[str, str] | None = None) -> None:
        self.log = tmp_path / "daemon.log"
        self._log_fh = open(self.log, "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "service",
                "-v",
                "serve",
                *args,
                *([] if "--detector" in args else ["--detector", "sarm"]),
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=self._log_fh,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
        )
        self.stdout: list[str] = []
        self.url = ""

    def wait_serving(self, timeout: float = 90.0) -> str:
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.stdout.append(line)
            if line.startswith("serving "):
                self.url = line.split()[1].rstrip("/")
                return self.url
        raise AssertionError(f"daemon did not start: {self.stdout} {self.log.read_text()[-2000:]}")

    def get(self, path: str) -> httpx.Response:
        return httpx.get(self.url + path, timeout=5.0)

    def wait_count(self, camera: str, timeout: float = 30.0) -> dict[str, object]:
        """The camera's count document, once the API answers it."""

        def answered() -> httpx.Response | None:
            response = self.get(f"/api/v1/cameras/{camera}/count")
            return response if response.status_code == 200 else None

        answer = wait_until(answered, timeout, 0.2)
        assert answer is not None, f"no count for {camera}"
        return answer.json()  # type: ignore[no-any-return]

    def metric(self, name: str) -> float:
        """The value of the ``/metrics`` line that starts with ``name`` (0.0 when there is none)."""
        for line in self.get("/metrics").text.splitlines():
            if line.startswith(name):
                return float(line.rsplit(" ", 1)[1])
        return 0.0

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)
        if self.proc.stdout is not None:
            self.stdout += self.proc.stdout.readlines()
            self.proc.stdout.close()
        self._log_fh.close()

    def output(self) -> str:
        return "".join(self.stdout) + self.log.read_text()


def write_config(
    path: Path, clip: Path, weights: Path, data_dir: Path, flush: float, extra: str = ""
) -> Path:
    path.write_text(
        f"""
cameras:
  - id: lobby
    source: {clip}
    loop: true
{extra}
model:
  detector: sarm
  weights: {weights}
store:
  flush_interval_s: {flush}
zenoh:
  enabled: false
http:
  port: 0
data_dir: {data_dir}
"""
    )
    return path


def rows(db: Path, camera: str = "lobby") -> list[tuple[int, int]]:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return conn.execute("SELECT ts, count FROM counts WHERE camera = ? ORDER BY ts", (camera,)).fetchall()
    finally:
        conn.close()


def test_sigterm_stops_flushes_history_and_exits_0(media: dict[str, Path], tmp_path: Path) -> None:
    data = tmp_path / "data"
    config = write_config(
        tmp_path / "d.yaml", media["clip"], media["weights"], data, flush=60
    )  # no periodic flush
    served = Served(["--config", str(config)], tmp_path)
    try:
        served.wait_serving()
        first = served.wait_count("lobby")
        assert first["count"] == 16
        second = str(first["timestamp"])[:19]  # "2026-01-01T12:00:00": a history row per second
        assert wait_until(lambda: str(served.wait_count("lobby")["timestamp"])[:19] > second, 30, 0.2)
        stop_at = time.time()
        served.proc.send_signal(signal.SIGTERM)
        code = served.proc.wait(60)  # TimeoutExpired if SIGTERM does not stop it
    finally:
        served.stop()
    assert code == 0, served.output()[-2000:]
    history = rows(data / "history.sqlite3")
    assert len(history) >= 2 and all(count == 16 for _, count in history)
    assert history[-1][0] >= int(stop_at) - 1  # the last second's row was flushed on the way out
    conn = sqlite3.connect(data / "history.sqlite3")
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_sigkill_loses_no_acknowledged_row(media: dict[str, Path], tmp_path: Path) -> None:
    data = tmp_path / "data"
    config = write_config(tmp_path / "d.yaml", media["clip"], media["weights"], data, flush=0.2)
    served = Served(["--config", str(config)], tmp_path)
    try:
        served.wait_serving()
        served.wait_count("lobby")
        db = data / "history.sqlite3"
        assert wait_until(lambda: len(rows(db)) >= 3, 15)
        seen = rows(db)  # committed: any reader sees them
        served.proc.kill()
        served.proc.wait(10)
    finally:
        served.stop()
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()
    after = rows(db)
    assert set(seen) <= set(after)


def test_bad_config_exits_2_with_the_place(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("cameras:\n  - id: a\n    source: x.mp4\n    rtsp_transport: quic\n")
    result = subprocess.run(
        [sys.executable, "-m", "service", "serve", "--config", str(bad)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{bad}:4:21: cameras[0].rtsp_transport:" in lines[0]


def serve_clip_and(media: dict[str, Path], tmp_path: Path, second: str) -> Served:
    """``occupancy serve`` on the looped clip (cam0) and ``second`` (cam1), HTTP on a free port."""
    return Served(
        [
            "--source", str(media["clip"]),
            "--source", second,
            "--loop",
            "--http", "127.0.0.1:0",
            "--data-dir", str(tmp_path / "data"),
            "--weights", str(media["weights"]),
        ],
        tmp_path,
    )  # fmt: skip


def test_absent_camera_reconnects_others_run_and_no_credentials_leak(
    media: dict[str, Path], tmp_path: Path
) -> None:
    dead = f"rtsp://admin:{SECRET}@127.0.0.1:{dm.free_port()}/stream"
    served = serve_clip_and(media, tmp_path, dead)
    try:
        served.wait_serving()
        assert served.wait_count("cam0")["count"] == 16
        states = lambda: {c["id"]: c["state"] for c in served.get("/api/v1/cameras").json()}  # noqa: E731
        assert wait_until(lambda: states().get("cam1") == "reconnecting", 60, 0.3), states()
        assert states() == {"cam0": "streaming", "cam1": "reconnecting"}
        bodies = [
            served.get(p).text for p in ("/api/v1/cameras", "/api/v1/health", "/api/v1/cameras/cam1/count")
        ]
        reconnects = 'occupancy_reconnects_total{camera="cam1"}'
        assert wait_until(lambda: served.metric(reconnects) >= 3, 60, 0.3), "fewer than 3 reconnect attempts"
        served.proc.send_signal(signal.SIGTERM)
        assert served.proc.wait(10) == 0
    finally:
        served.stop()
    text = served.output() + "".join(bodies)
    assert "cam1" in text and "reconnecting" in text
    assert SECRET not in text
    assert "rtsp://***@127.0.0.1" in text


def test_demo_serves_its_clip_and_the_dashboard_and_stops_on_sigterm(
    media: dict[str, Path], tmp_path: Path
) -> None:
    log_path = tmp_path / "demo.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            [
                sys.executable, "-m", "service", "demo",
                "--clip", str(media["clip"]),
                "--weights", str(media["weights"]),
                "--http", "127.0.0.1:0",
                "--no-zenoh",
                "--data-dir", str(tmp_path / "data"),
            ],
            cwd=REPO, stdout=subprocess.PIPE, stderr=log, text=True,
        )  # fmt: skip
    try:
        assert proc.stdout is not None
        links: dict[str, str] = {}
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and "API docs" not in links:
            line = proc.stdout.readline()
            if not line:
                break
            name, sep, rest = line.partition(":")
            if sep and rest.strip().startswith("http://"):
                links[name] = rest.split()[0]
        url, viewer = links.get("dashboard", ""), links.get("live view", "")
        assert url.startswith("http://127.0.0.1:"), links
        assert viewer == url + "view/demo", links  # the demo's camera is "demo", not "cam0"
        assert wait_until(
            lambda: httpx.get(url + "api/v1/cameras/demo/count", timeout=5).status_code == 200, 30
        )
        page = httpx.get(url, timeout=5)
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]  # the dashboard
        view = httpx.get(viewer, timeout=5)
        assert view.status_code == 200 and "text/html" in view.headers["content-type"]  # the live view
        assert httpx.get(links["API docs"], timeout=5).status_code == 200
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()
    logged = log_path.read_text()
    assert "camera demo: stopped (stop requested)" in logged, logged[-2000:]
    assert "stopped stopped" not in logged


def test_http_port_in_use_exits_2(media: dict[str, Path], tmp_path: Path) -> None:
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        result = subprocess.run(
            [
                sys.executable, "-m", "service", "serve",
                "--source", str(media["clip"]),
                "--weights", str(media["weights"]),
                "--http", f"127.0.0.1:{port}",
                "--data-dir", str(tmp_path / "data"),
            ],
            cwd=REPO, capture_output=True, text=True, timeout=90,
        )  # fmt: skip
    assert result.returncode == 2, result.stderr[-2000:]
    assert f"127.0.0.1:{port}" in result.stderr.strip().splitlines()[-1]


def test_sigterm_while_a_camera_hangs_in_open_still_exits_0_within_5s(
    media: dict[str, Path], tmp_path: Path
) -> None:
    import socket

    with socket.socket() as silent:  # accepts, never answers: the reader sits in FFmpeg's open
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        port = silent.getsockname()[1]
        served = serve_clip_and(media, tmp_path, f"rtsp://127.0.0.1:{port}/never")
        try:
            served.wait_serving()
            served.wait_count("cam0")
            served.proc.send_signal(signal.SIGTERM)
            code = served.proc.wait(60)  # TimeoutExpired if SIGTERM does not stop it
        finally:
            served.stop()
    assert code == 0
    assert rows(tmp_path / "data" / "history.sqlite3", "cam0")


def test_under_systemd_it_notifies_ready_and_pings_the_watchdog_while_healthy(
    media: dict[str, Path], tmp_path: Path
) -> None:
    import socket

    notify_path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(notify_path)
    sock.settimeout(90.0)
    config = write_config(tmp_path / "c.yaml", media["clip"], media["weights"], tmp_path / "data", 0.5)
    served = Served(
        ["--config", str(config)], tmp_path, env={"NOTIFY_SOCKET": notify_path, "WATCHDOG_USEC": "1000000"}
    )
    try:
        served.wait_serving()
        messages = [sock.recv(512).decode()]
        assert messages[0].startswith("READY=1"), messages
        served.wait_count("lobby")
        deadline = time.monotonic() + 30
        while "WATCHDOG=1" not in messages and time.monotonic() < deadline:
            messages.append(sock.recv(512).decode())
        assert "WATCHDOG=1" in messages, messages
        served.proc.send_signal(signal.SIGTERM)
        assert served.proc.wait(10) == 0
        while "STOPPING=1" not in messages:
            messages.append(sock.recv(512).decode())
    finally:
        served.stop()
        sock.close()


def test_sighup_reloads_the_weights_file_without_a_restart(media: dict[str, Path], tmp_path: Path) -> None:
    weights = tmp_path / "site.pt"
    shutil.copy(media["weights"], weights)  # 16 boxes a frame
    config = write_config(tmp_path / "d.yaml", media["clip"], weights, tmp_path / "data", flush=1)
    served = Served(["--config", str(config)], tmp_path)
    try:
        served.wait_serving()
        assert served.wait_count("lobby")["count"] == 16
        other = dm.make_constant_weights(tmp_path / "other.pt", level=1)
        shutil.copyfile(other, weights)
        os.utime(weights, (1, 1))  # same size as before; an unchanged-looking file waits for SIGHUP
        served.proc.send_signal(signal.SIGHUP)
        wait_until(lambda: served.get("/api/v1/cameras/lobby/count").json()["count"] != 16, 60, 0.2)
        count = served.get("/api/v1/cameras/lobby/count").json()["count"]
        assert count != 16 and served.proc.poll() is None  # new weights, same process
    finally:
        served.stop()
    assert "reloaded the daemon's weights" in served.log.read_text()
