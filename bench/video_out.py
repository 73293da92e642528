"""``occupancy bench video-out``: glass-to-glass delay over RTSP and HLS, and the pipeline's rates with
RTSP and HLS clients attached.

**Delay.** A feed thread draws frames with their index in a 16-bit block code across the top, notes
the wall-clock time right before each enters the pipeline's own encoder
(:class:`service.pipeline.encode.H264Encoder`, the daemon's settings) and publishes the access units
on a hub that the real HTTP API (HLS) and the real RTSP server process read. A client in this
process decodes (PyAV/FFmpeg), reads the index back from the picture and takes the time again:

- RTSP: ``rtsp://.../cam0`` over TCP, ``fflags=nobuffer``, every frame.
- HLS: the playlist polled every 50 ms, each new segment fetched at once and decoded (init + segment);
  a segment is listed only once it is complete, so a frame waits for the rest of its segment. A
  player that starts three segments behind the live edge (Safari's default) adds about three segment
  lengths on top.
- LL-HLS: blocking playlist reloads at the preload hint (``_HLS_msn``/``_HLS_part``), each new part
  fetched at once and fed to one running decoder: a frame waits for the rest of its part. A player's
  ``PART-HOLD-BACK`` (3 parts) comes on top.

**Rates.** The real daemon (``occupancy serve`` in-process: a rendered clip in a loop, the shipped
weights) with RTSP and HLS on; frames encoded and detection passes per second with no clients, then
with ``--rtsp-clients`` ``ffmpeg -rtsp_transport tcp -i rtsp://... -c copy -f null -`` and
``--hls-clients`` ``ffmpeg -i .../index.m3u8 -c copy -f null -`` processes attached (they take every
byte without decoding, so their CPU is small; it is not charged to the daemon's process either way).
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.options import add_json, add_runs
from service.hub import Hub
from service.types import CameraInfo, CameraState, CameraStatus

BITS = 16
CELL = 24  # pixels per code block
WARMUP_FRAMES = 30


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=12.0, help="length of each measured phase")
    add_runs(parser, 2, "baseline/loaded phase pairs (medians reported)")
    parser.add_argument("--rtsp-clients", type=int, default=5, help="RTSP clients in the loaded phase")
    parser.add_argument("--hls-clients", type=int, default=5, help="HLS clients in the loaded phase")
    parser.add_argument("--segment-s", type=float, default=1.0, help="hls.segment_s")
    parser.add_argument("--part-s", type=float, default=0.2, help="hls.part_s (LL-HLS parts; 0: none)")
    parser.add_argument("--gop", type=int, default=15, help="video.gop (keyframe every GOP frames)")
    parser.add_argument("--fps", type=float, default=15.0, help="frame rate of the delay feed")
    parser.add_argument("--skip-rates", action="store_true", help="only the delay measurement")
    parser.add_argument("--weights", default=None, help="detector weights for the daemon (default: shipped)")
    add_json(parser)


# ------------------------------------------------------------------------------------- the code


def stamp(image: np.ndarray, index: int) -> None:
    """Write ``index`` (16 bits) as black/white ``CELL`` x ``CELL`` blocks along the top edge, in place."""
    for bit in range(BITS):
        value = 255 if index >> bit & 1 else 0
        image[:CELL, bit * CELL : (bit + 1) * CELL] = value


def read_stamp(gray: np.ndarray) -> int:
    """The index that :func:`stamp` wrote, from a decoded ``[H, W]`` luma plane."""
    index = 0
    half = CELL // 2
    for bit in range(BITS):
        block = gray[half // 2 : CELL - half // 2, bit * CELL + half // 2 : (bit + 1) * CELL - half // 2]
        if float(block.mean()) > 128:
            index |= 1 << bit
    return index


class StampedFeed:
    """Frames with their index, through the pipeline's encoder, onto ``hub``'s camera ``cam0``."""

    def __init__(self, hub: Hub, *, width: int, height: int, fps: float, gop: int) -> None:
        from service.config.model import VideoConfig
        from service.pipeline.encode import H264Encoder

        self.cam = hub.cameras()[0]
        self.fps = fps
        self.encoder = H264Encoder("cam0", width, height, fps, VideoConfig(gop=gop))
        self.entered: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="stamped-feed", daemon=True)
        rng = np.random.default_rng(0)
        self._background = rng.integers(40, 200, (height, width, 3), dtype=np.uint8)

    def start(self) -> StampedFeed:
        self.cam.status.publish(CameraStatus("cam0", CameraState.STREAMING, time.time()))
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def _run(self) -> None:
        from service.pipeline.encode import PTS_HZ

        period = 1.0 / self.fps
        next_at = time.perf_counter()
        index = 0
        while not self._stop.is_set():
            image = np.roll(self._background, index * 4, axis=1)  # moving content: real P-frames
            stamp(image, index % (1 << BITS))
            self.entered[index % (1 << BITS)] = time.time()
            for sample in self.encoder.encode(image, round(index * PTS_HZ / self.fps)):
                if self.cam.video_format is None and self.encoder.video_format is not None:
                    self.cam.video_format = self.encoder.video_format
                self.cam.video.publish(sample)
            self.cam.publish_frame(image, index)
            index += 1
            next_at += period
            time.sleep(max(0.0, next_at - time.perf_counter()))


def _summary(delays: list[float]) -> dict[str, float | int]:
    if not delays:
        return {"frames": 0}
    ms = sorted(d * 1000 for d in delays)
    return {
        "frames": len(ms),
        "median_ms": round(statistics.median(ms), 1),
        "p90_ms": round(ms[int(0.9 * (len(ms) - 1))], 1),
        "min_ms": round(ms[0], 1),
        "max_ms": round(ms[-1], 1),
    }


def rtsp_delays(url: str, feed: StampedFeed, frames: int) -> list[float]:
    """Glass-to-glass seconds of ``frames`` frames read over RTSP/TCP (after a warm-up)."""
    import av

    delays: list[float] = []
    options = {"rtsp_transport": "tcp", "fflags": "nobuffer", "flags": "low_delay"}
    with av.open(url, options=options, timeout=30) as container:
        stream = container.streams.video[0]
        seen = 0
        for packet in container.demux(stream):
            for frame in packet.decode():
                now = time.time()
                seen += 1
                index = read_stamp(frame.to_ndarray(format="gray"))
                if seen > WARMUP_FRAMES and index in feed.entered:
                    delays.append(now - feed.entered[index])
            if len(delays) >= frames:
                break
    return delays


def hls_delays(base: str, feed: StampedFeed, segments: int) -> list[float]:
    """Glass-to-glass seconds of every frame of ``segments`` segments, each fetched once listed."""
    import av
    import httpx
    import m3u8

    delays: list[float] = []
    done: set[str] = set()
    inits: dict[str, bytes] = {}
    first = True
    with httpx.Client(base_url=base, timeout=30) as client:
        while len(done) < segments + 1:
            playlist = m3u8.loads(client.get("index.m3u8").text)
            for seg in playlist.segments:
                if not seg.uri or seg.uri in done:  # (no URI: the parts of the segment in progress)
                    continue
                done.add(seg.uri)
                if first:  # what was listed before we started: not a live measurement
                    continue
                init_uri = seg.init_section.uri
                if init_uri not in inits:
                    inits[init_uri] = client.get(init_uri).content
                data = inits[init_uri] + client.get(seg.uri).content
                with av.open(io.BytesIO(data), mode="r", format="mp4") as container:
                    for frame in container.decode(video=0):
                        now = time.time()
                        index = read_stamp(frame.to_ndarray(format="gray"))
                        if index in feed.entered:
                            delays.append(now - feed.entered[index])
            first = False
            time.sleep(0.05)
    return delays


def _mdat_payloads(data: bytes) -> list[bytes]:
    """The ``mdat`` payloads (one AVCC sample each) of a run of moof+mdat fragments."""
    out, at = [], 0
    while at + 8 <= len(data):
        size = int.from_bytes(data[at : at + 4], "big")
        if data[at + 4 : at + 8] == b"mdat":
            out.append(data[at + 8 : at + size])
        at += max(size, 8)
    return out


def _parameter_sets(init: bytes) -> bytes:
    """SPS and PPS of an init segment's ``avcC`` record, as Annex-B."""
    at = init.index(b"avcC") + 4
    sps_len = int.from_bytes(init[at + 6 : at + 8], "big")
    sps = init[at + 8 : at + 8 + sps_len]
    pps_at = at + 8 + sps_len + 1
    pps_len = int.from_bytes(init[pps_at : pps_at + 2], "big")
    pps = init[pps_at + 2 : pps_at + 2 + pps_len]
    return b"\x00\x00\x00\x01" + sps + b"\x00\x00\x00\x01" + pps


def _annexb(sample: bytes) -> bytes:
    """Length-prefixed NAL units -> start codes."""
    out, at = [], 0
    while at + 4 <= len(sample):
        size = int.from_bytes(sample[at : at + 4], "big")
        out.append(b"\x00\x00\x00\x01" + sample[at + 4 : at + 4 + size])
        at += 4 + size
    return b"".join(out)


def ll_hls_delays(base: str, feed: StampedFeed, frames: int) -> list[float]:
    """Glass-to-glass seconds over LL-HLS as a player does it: blocking playlist reloads at the
    preload hint, each new part fetched at once and fed to one running decoder."""
    import av
    import httpx
    import m3u8

    delays: list[float] = []
    fetched: set[str] = set()
    decoder: Any = None
    parameter_sets = b""
    start = True
    with httpx.Client(base_url=base, timeout=30) as client:
        playlist = m3u8.loads(client.get("index.m3u8").text)
        if playlist.preload_hint is None:
            raise RuntimeError("no LL-HLS preload hint: hls.part_s is 0")
        init_uri = ""
        while len(delays) < frames:
            msn, part = (int(x) for x in playlist.preload_hint.uri.split("?")[0][5:-4].split("."))
            text = client.get("index.m3u8", params={"_HLS_msn": msn, "_HLS_part": part}).text
            playlist = m3u8.loads(text)
            for seg in playlist.segments:
                if seg.init_section is not None:
                    init_uri = seg.init_section.uri
                for p in seg.parts:
                    if p.uri in fetched:
                        continue
                    fetched.add(p.uri)
                    if start or (decoder is None and not p.independent):
                        continue  # listed before we started, or not decodable from here
                    data = client.get(p.uri).content
                    if decoder is None:
                        decoder = av.CodecContext.create("h264", "r")
                        parameter_sets = _parameter_sets(client.get(init_uri).content)
                    for k, sample in enumerate(_mdat_payloads(data)):
                        unit = (parameter_sets if p.independent and k == 0 else b"") + _annexb(sample)
                        for frame in decoder.decode(av.Packet(unit)):
                            now = time.time()
                            index = read_stamp(frame.to_ndarray(format="gray"))
                            if index in feed.entered:
                                delays.append(now - feed.entered[index])
            start = False
    return delays


def measure_delay(args: argparse.Namespace) -> dict[str, Any]:
    """The delay part: stamped feed -> encoder -> hub -> (RTSP server | HLS) -> PyAV client."""
    from service.api import create_app
    from service.api.server import ApiServer
    from service.config.model import HlsConfig, HttpConfig, RtspConfig
    from service.publishers.rtsp import RtspPublisher

    hub = Hub([CameraInfo("cam0", "cam0", "synthetic://stamped")])
    feed = StampedFeed(hub, width=640, height=480, fps=args.fps, gop=args.gop).start()
    http = HttpConfig(host="127.0.0.1", port=0)
    hls = HlsConfig(segment_s=args.segment_s, part_s=min(args.part_s, args.segment_s))
    server = ApiServer(create_app(hub, None, http, hls_config=hls), http)
    server.start()
    rtsp = RtspPublisher(hub, RtspConfig(port=0), "127.0.0.1", None).start()
    try:
        rtsp_result = _summary(rtsp_delays(rtsp.url("cam0"), feed, 150))
        base = f"{server.url}/api/v1/cameras/cam0/hls/"
        hls_result = _summary(hls_delays(base, feed, 6))
        ll_result = _summary(ll_hls_delays(base, feed, 150)) if hls.part_s > 0 else {"frames": 0}
    finally:
        rtsp.close()
        server.stop(2.0)
        feed.stop()
    return {
        "feed": f"640x480 @ {args.fps:g} fps, gop {args.gop}, the pipeline's H264Encoder",
        "segment_s": args.segment_s,
        "part_s": hls.part_s,
        "rtsp_tcp": rtsp_result,
        "hls": hls_result,
        "ll_hls": ll_result,
    }


# ------------------------------------------------------------------------------------ the rates


def _process_cpu_s(pid: int | None) -> float:
    """CPU seconds (user + system) of process ``pid`` so far, from ``/proc`` (0.0 where unknown)."""
    import os

    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _clients(args: argparse.Namespace, rtsp_url: str, hls_url: str) -> list[subprocess.Popen[bytes]]:
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise RuntimeError("ffmpeg is not installed (Debian: ffmpeg)")
    base = [ffmpeg, "-nostdin", "-loglevel", "error"]
    procs = []
    for _ in range(args.rtsp_clients):
        cmd = [*base, "-rtsp_transport", "tcp", "-i", rtsp_url, "-c", "copy", "-f", "null", "-"]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    for _ in range(args.hls_clients):
        cmd = [*base, "-live_start_index", "-1", "-i", hls_url, "-c", "copy", "-f", "null", "-"]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return procs


def measure_rates(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """The real daemon's frames encoded/s and detections/s, without and with the clients."""
    from bench.api import _render_clip, _shipped_weights
    from service.app import Daemon
    from service.config.model import DaemonConfig

    clip = _render_clip(tmp / "clip.mp4")
    config = DaemonConfig.model_validate(
        {"cameras": [{"id": "cam0", "source": str(clip), "loop": True}], "data_dir": str(tmp / "data")}
    )
    config.http.port = 0
    config.zenoh.enabled = False
    config.store.enabled = False
    config.video.gop = args.gop
    config.hls.segment_s = args.segment_s
    config.rtsp.enabled = True
    config.rtsp.port = 0
    weights = Path(args.weights) if args.weights else _shipped_weights()
    if weights is not None:
        config.model.weights = weights
    daemon = Daemon(config).start()
    try:
        if daemon.rtsp is None:
            raise RuntimeError(f"RTSP is off: {daemon.hub.outputs.get('rtsp')}")
        counters = daemon.hub.cameras()[0].counters
        rtsp_url = daemon.rtsp.url("cam0")
        hls_url = f"http://127.0.0.1:{daemon.http_port}/api/v1/cameras/cam0/hls/index.m3u8"

        pid = daemon.rtsp.pid

        def rates(seconds: float) -> tuple[float, float, float, float]:
            f0, d0, t0 = counters.frames_encoded, counters.detections_run, time.perf_counter()
            c0, s0 = time.process_time(), _process_cpu_s(pid)
            time.sleep(seconds)
            span = time.perf_counter() - t0
            return (
                (counters.frames_encoded - f0) / span,
                (counters.detections_run - d0) / span,
                (time.process_time() - c0) / span,
                (_process_cpu_s(pid) - s0) / span,
            )

        time.sleep(4.0)  # warm-up: detector, encoder, first keyframes
        base: list[tuple[float, float, float, float]] = []
        loaded: list[tuple[float, float, float, float]] = []
        attached: list[int] = []
        for _ in range(args.runs):
            base.append(rates(args.seconds))
            procs = _clients(args, rtsp_url, hls_url)
            try:
                time.sleep(4.0)  # the clients connect (RTSP: next keyframe; HLS: first segment)
                loaded.append(rates(args.seconds))
                attached.append(daemon.rtsp.watchers["cam0"])
                alive = sum(p.poll() is None for p in procs)
            finally:
                for proc in procs:
                    proc.terminate()
                for proc in procs:
                    proc.wait(5)
            if alive < len(procs):
                raise RuntimeError(f"only {alive} of {len(procs)} clients ran through the phase")
            time.sleep(1.5)
    finally:
        daemon.stop()

    def med(rows: list[tuple[float, float, float, float]], k: int) -> float:
        return round(statistics.median(r[k] for r in rows), 2)

    def phase(rows: list[tuple[float, float, float, float]]) -> dict[str, float]:
        return {
            "encoded_fps": med(rows, 0),
            "detect_hz": med(rows, 1),
            "cpu_cores": med(rows, 2),
            "rtsp_server_cpu_cores": med(rows, 3),
        }

    return {
        "weights": str(weights) if weights else "shipped default",
        "rtsp_clients": args.rtsp_clients,
        "hls_clients": args.hls_clients,
        "rtsp_clients_seen": min(attached) if attached else 0,
        "baseline": phase(base),
        "loaded": phase(loaded),
        "encoded_fps_ratio": round(med(loaded, 0) / max(med(base, 0), 1e-9), 3),
    }


def run(args: argparse.Namespace) -> int:
    try:
        import m3u8  # noqa: F401 - the HLS clients read the playlists with it
    except ImportError:
        from service.errors import UsageError

        raise UsageError(
            "bench video-out: the HLS clients need m3u8: pip install 'fisheye-occupancy[test]'"
        ) from None
    result: dict[str, Any] = {"delay": measure_delay(args)}
    if not args.skip_rates:
        with tempfile.TemporaryDirectory() as tmp:
            result["rates"] = measure_rates(args, Path(tmp))
    if args.json:
        print(json.dumps(result))
        return 0
    delay = result["delay"]
    print(f"glass-to-glass ({delay['feed']}, hls.segment_s {delay['segment_s']}, part_s {delay['part_s']}):")
    for name in ("rtsp_tcp", "hls", "ll_hls"):
        r = delay[name]
        print(
            f"  {name:8s} median {r.get('median_ms')} ms, p90 {r.get('p90_ms')} ms "
            f"(min {r.get('min_ms')}, max {r.get('max_ms')}; {r['frames']} frames)"
        )
    if "rates" in result:
        r = result["rates"]
        print(f"pipeline with {r['rtsp_clients']} RTSP + {r['hls_clients']} HLS clients ({r['weights']}):")
        for phase in ("baseline", "loaded"):
            p = r[phase]
            print(
                f"  {phase:8s} {p['encoded_fps']} frames/s, {p['detect_hz']} detections/s, daemon "
                f"{p['cpu_cores']} cores, RTSP server process {p['rtsp_server_cpu_cores']} cores"
            )
        print(f"  loaded/baseline frames/s: {r['encoded_fps_ratio']}")
    sys.stdout.flush()
    return 0
