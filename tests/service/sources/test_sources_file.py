"""Files and image sequences through a real ``SourceReader`` (PyAV decoding, pacing, loop, bad input)."""

from __future__ import annotations

import random
from fractions import Fraction
from pathlib import Path

import av
import daemon_media as dm
from polling import wait_until

from service.config.model import CameraConfig
from service.sources import LatestFrame, SourceReader
from service.sources.frame import Frame
from service.types import CameraState


def collecting_mailbox(frames: list[Frame]) -> LatestFrame:
    """A mailbox that also records every frame put into it (the test is the consumer)."""
    box = LatestFrame()
    original = box.put

    def put(frame: Frame) -> None:
        frames.append(frame)
        original(frame)

    box.put = put  # type: ignore[method-assign]
    return box


def run_reader(camera: CameraConfig, cam, *, work_side: int = 1024, until=None, timeout: float = 10.0):  # type: ignore[no-untyped-def]
    frames: list[Frame] = []
    reader = SourceReader(camera, cam, collecting_mailbox(frames), work_side=work_side)
    reader.start()
    wait_until(lambda: not reader.alive or (until is not None and until(frames)), timeout, 0.02)
    reader.stop()
    assert reader.join(5.0)
    return reader, frames


def test_file_is_paced_at_its_native_rate(clip: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    cam, log = make_cam()
    _, frames = run_reader(CameraConfig(id="cam0", source=str(clip)), cam)
    assert len(frames) == 30
    assert [f.index for f in frames] == list(range(30))
    # no frame is handed on before its time in the file (15 fps), not as fast as decoding goes
    # (a busy machine can only make frames later, never earlier)
    early = [f.index for f in frames if f.arrival - frames[0].arrival < f.index / 15 - 0.005]
    assert early == [], early
    assert log.states[-1] is CameraState.STOPPED and log.items[-1].detail == "end of file"
    assert CameraState.STREAMING in log.states
    assert cam.counters.frames_in == 30 and cam.counters.bad_frames == 0


def test_file_loops_and_frames_are_scaled_to_the_work_size(clip: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    cam, log = make_cam()
    short = dm.make_clip(clip.parent / "short.mp4", frames=5, width=320, height=240)
    _, frames = run_reader(
        CameraConfig(id="cam0", source=str(short), loop=True),
        cam,
        work_side=160,
        until=lambda f: len(f) >= 12,
    )
    assert len(frames) >= 12
    assert frames[0].image.shape == (120, 160, 3)
    assert frames[0].scale == 2.0 and frames[0].original_size == (320, 240)
    assert CameraState.STOPPED not in log.states[:-1]  # looped, only stopped by stop()


def test_image_folder_and_glob_play_in_name_order(tmp_path: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    folder = dm.make_images(tmp_path / "imgs", frames=4)
    (folder / "notes.txt").write_text("not an image")
    (folder / "frame_0002.jpg").write_bytes(b"\xff\xd8 broken jpeg")  # unreadable: skipped, counted
    for source in (str(folder), str(folder / "frame_*.jpg")):
        cam, log = make_cam()
        _, frames = run_reader(CameraConfig(id="cam0", source=source, fps=20), cam)
        assert len(frames) == 3
        assert cam.counters.bad_frames == 1
        assert log.states[-1] is CameraState.STOPPED


def test_missing_file_fails_after_a_few_tries_with_delays(tmp_path: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    cam, log = make_cam()
    camera = CameraConfig(
        id="cam0", source=str(tmp_path / "absent.mp4"), reconnect_min_s=0.1, reconnect_max_s=0.2
    )
    reader, frames = run_reader(camera, cam)
    assert frames == []
    assert log.states[-1] is CameraState.FAILED
    assert CameraState.RECONNECTING in log.states
    assert len(reader.delays) == 2 and all(0.1 <= d <= 0.2 for d in reader.delays)


def test_garbage_file_gives_an_error_state_and_no_frame(tmp_path: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(random.Random(0).randbytes(50_000))
    cam, log = make_cam()
    camera = CameraConfig(id="cam0", source=str(garbage), reconnect_min_s=0.1, reconnect_max_s=0.1)
    reader, frames = run_reader(camera, cam)
    assert frames == []
    assert log.states[-1] is CameraState.FAILED
    assert not reader.alive


def test_truncated_file_plays_what_it_has_then_stops(clip: Path, tmp_path: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    data = clip.read_bytes()
    truncated = tmp_path / "truncated.mp4"
    truncated.write_bytes(data[: len(data) * 2 // 3])
    cam, log = make_cam()
    camera = CameraConfig(id="cam0", source=str(truncated), reconnect_min_s=0.1, reconnect_max_s=0.1)
    _, frames = run_reader(camera, cam)
    assert log.states[-1] in (CameraState.STOPPED, CameraState.FAILED)
    assert all(f.image.shape == (320, 320, 3) for f in frames)


def raw_h264(path: Path, parts: list[tuple[int, int, int]], corrupt_at: float | None = None) -> Path:
    """An Annex-B H.264 elementary stream of ``(width, height, frames)`` parts, optionally damaged."""
    data = b""
    for width, height, count in parts:
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height, ctx.pix_fmt = width, height, "yuv420p"
        ctx.time_base, ctx.framerate = Fraction(1, 15), Fraction(15)
        ctx.options = {"preset": "ultrafast", "g": "5", "bf": "0"}
        for i in range(count):
            f = av.VideoFrame.from_ndarray(dm.moving_frame(i, width, height), format="bgr24").reformat(
                format="yuv420p"
            )
            f.pts = i
            data += b"".join(bytes(p) for p in ctx.encode(f))
        data += b"".join(bytes(p) for p in ctx.encode(None))
    if corrupt_at is not None:
        damaged = bytearray(data)
        rng = random.Random(1)
        start = int(len(damaged) * corrupt_at)
        for i in range(start, start + 300):
            damaged[i] = rng.randrange(256)
        data = bytes(damaged)
    path.write_bytes(data)
    return path


def test_resolution_change_mid_stream_keeps_reading(tmp_path: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    source = raw_h264(tmp_path / "res.h264", [(320, 240, 10), (160, 120, 10)])
    cam, log = make_cam()
    _, frames = run_reader(CameraConfig(id="cam0", source=str(source)), cam)
    sizes = [f.original_size for f in frames]
    assert sizes[0] == (320, 240) and sizes[-1] == (160, 120)
    assert all(f.image.shape[:2] == (f.original_size[1], f.original_size[0]) for f in frames)
    assert log.states[-1] is CameraState.STOPPED


def test_damaged_frames_are_not_handed_on(tmp_path: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    # 0.3 of the way in lands in a P-frame's slice data: FFmpeg flags that frame corrupt.
    source = raw_h264(tmp_path / "bad.h264", [(320, 240, 10), (160, 120, 10)], corrupt_at=0.3)
    cam, _ = make_cam()
    _, frames = run_reader(CameraConfig(id="cam0", source=str(source)), cam)
    assert cam.counters.bad_frames >= 1
    assert len(frames) + cam.counters.bad_frames <= 20
    assert len(frames) >= 10  # the rest of the stream recovered at the next keyframe


def test_fps_cap_skips_frames_and_nominal_rate_is_known(clip: Path, make_cam) -> None:  # type: ignore[no-untyped-def]
    cam, _ = make_cam()
    _, frames = run_reader(CameraConfig(id="cam0", source=str(clip), fps=5), cam)
    assert 9 <= len(frames) <= 11  # 30 frames at 15 fps capped to 5 per second
    assert frames[0].source_fps == 15.0
    assert cam.counters.bad_frames == 0  # skipped by the cap, not counted as bad
