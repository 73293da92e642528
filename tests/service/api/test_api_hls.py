"""HLS on a live server: real H.264 (libx264) through the fanout, HTTP on loopback, m3u8 and PyAV reading it."""

from __future__ import annotations

import io
import logging
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import api_support
import av
import httpx
import m3u8
import numpy as np
import pytest
from api_support import HEIGHT, WIDTH
from polling import wait_until

from service.api import create_app
from service.api.server import ApiServer
from service.config.model import HlsConfig, HttpConfig, VideoConfig
from service.hub import Hub
from service.pipeline.encode import PTS_HZ, H264Encoder

PLAYLIST = "/api/v1/cameras/cam0/hls/index.m3u8"
BASE = "/api/v1/cameras/cam0/hls/"


@dataclass
class HlsLive:
    server: ApiServer
    hub: Hub
    feed: Any
    fps: float
    gop: int

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.server.url, timeout=30)


@pytest.fixture
def hls_serve() -> Iterator[Callable[..., HlsLive]]:
    """``hls_serve(fps=, gop=, token=, **hls)`` -> a started server with a live synthetic camera."""
    started: list[tuple[ApiServer, Any]] = []

    def start(*, fps: float = 30.0, gop: int = 5, token: str | None = None, **hls: Any) -> HlsLive:
        config = HttpConfig(host="127.0.0.1", port=0, token=token)
        hub, feeds = api_support.synthetic_hub(1, width=WIDTH, height=HEIGHT, fps=fps, gop=gop)
        server = ApiServer(create_app(hub, None, config, hls_config=HlsConfig(**hls)), config)
        server.start()
        feeds[0].start()
        started.append((server, feeds[0]))
        return HlsLive(server, hub, feeds[0], fps, gop)

    yield start
    for server, feed in started:
        server.stop(2.0)
        feed.stop()


def fetch_playlist(client: httpx.Client, path: str = PLAYLIST) -> m3u8.M3U8:
    response = client.get(path)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("application/vnd.apple.mpegurl")
    return m3u8.loads(response.text, uri=str(client.base_url) + path)


def complete(playlist: m3u8.M3U8) -> list[m3u8.Segment]:
    """The finished segments (m3u8 lists the parts of the segment in progress as one without a URI)."""
    return [s for s in playlist.segments if s.uri]


def wait_for_segments(client: httpx.Client, count: int, timeout: float = 120.0) -> m3u8.M3U8:
    """Poll the playlist until it lists ``count`` finished segments; that playlist."""
    listed: list[m3u8.M3U8] = []

    def enough() -> bool:
        listed.append(fetch_playlist(client))
        return len(complete(listed[-1])) >= count

    assert wait_until(enough, timeout, 0.1), f"fewer than {count} segments: {listed[-1].dumps()}"
    return listed[-1]


def decode(data: bytes) -> list[av.VideoFrame]:
    with av.open(io.BytesIO(data), mode="r", format="mp4") as container:
        return list(container.decode(video=0))


def test_hls_playlist_parses_and_two_consecutive_segments_decode(hls_serve: Callable[..., HlsLive]) -> None:
    live = hls_serve(segment_s=0.5, playlist_segments=4)
    with live.client() as client:
        playlist = wait_for_segments(client, 3)
        assert playlist.version == 7 and playlist.is_independent_segments
        assert not playlist.is_endlist  # live
        assert playlist.target_duration >= round(max(s.duration for s in complete(playlist)))
        first, second = complete(playlist)[-2:]
        assert first.init_section is not None and first.init_section.uri.startswith("init-")
        assert first.program_date_time is not None
        init = client.get(BASE + first.init_section.uri)
        assert init.status_code == 200 and init.headers["content-type"] == "video/mp4"
        media = [client.get(BASE + s.uri) for s in (first, second)]
        assert all(r.status_code == 200 for r in media)
        assert {r.headers["content-type"] for r in media} == {"video/iso.segment"}
    frames = decode(init.content + media[0].content + media[1].content)
    assert {(f.width, f.height) for f in frames} == {(WIDTH, HEIGHT)}
    assert frames[0].key_frame  # each segment starts with an IDR frame
    # every frame of both segments decodes: their EXTINF durations add up to the frames' count
    assert len(frames) == round((first.duration + second.duration) * live.fps)
    alone = decode(init.content + media[1].content)  # the second segment alone decodes too
    assert alone and alone[0].key_frame and len(alone) == round(second.duration * live.fps)


@pytest.mark.parametrize("segment_s", [0.3, 1.0])
def test_hls_segment_lengths_follow_the_config(hls_serve: Callable[..., HlsLive], segment_s: float) -> None:
    live = hls_serve(segment_s=segment_s, playlist_segments=3, fps=30.0, gop=5)
    gop_s = live.gop / live.fps
    with live.client() as client:
        playlist = wait_for_segments(client, 3)
    for seg in complete(playlist):
        # at least segment_s, cut at the first keyframe after it: a whole number of GOPs
        assert segment_s - 1e-6 <= seg.duration < segment_s + gop_s + 1e-6
        gops = seg.duration / gop_s
        assert abs(gops - round(gops)) < 1e-3, seg.duration


def test_hls_playlist_stays_bounded_as_the_stream_runs(hls_serve: Callable[..., HlsLive]) -> None:
    live = hls_serve(segment_s=0.2, playlist_segments=3, fps=30.0, gop=3)
    seen: list[int] = []
    with live.client() as client:
        first = wait_for_segments(client, 1).media_sequence

        def a_dozen_slid_by() -> bool:
            playlist = fetch_playlist(client)
            assert 1 <= len(complete(playlist)) <= 3
            numbers = [int(s.uri.split("-")[1].split(".")[0]) for s in complete(playlist)]
            assert numbers == list(range(playlist.media_sequence, playlist.media_sequence + len(numbers)))
            assert not seen or playlist.media_sequence >= seen[-1]
            seen.append(playlist.media_sequence)
            return seen[-1] >= first + 12

        assert wait_until(a_dozen_slid_by, 120), seen
        # what slid out (beyond the two spares kept for slow players) is gone, the newest is there
        gone = client.get(f"{BASE}seg-{seen[-1] - 3}.m4s")
        assert gone.status_code == 404 and gone.json()["error"] == "segment_gone"
        assert client.get(f"{BASE}seg-{seen[-1]}.m4s").status_code == 200
    assert len(set(seen)) >= 12


def test_hls_token_in_the_query_is_carried_into_the_uris(hls_serve: Callable[..., HlsLive]) -> None:
    live = hls_serve(token="s3cret", segment_s=0.3)
    with live.client() as client:
        assert client.get(PLAYLIST).status_code == 401
        assert client.get(PLAYLIST, params={"token": "wrong"}).status_code == 401
        assert client.get(BASE + "seg-0.m4s").status_code == 401
        playlist = fetch_playlist(client, PLAYLIST + "?token=s3cret")
        while not complete(playlist):
            playlist = fetch_playlist(client, PLAYLIST + "?token=s3cret")
        seg = complete(playlist)[-1]
        assert seg.uri.endswith("?token=s3cret") and seg.init_section.uri.endswith("?token=s3cret")
        # what a native player does: resolve the URIs against the playlist's URL, no headers
        assert client.get(seg.absolute_uri).status_code == 200
        assert client.get(seg.init_section.absolute_uri).status_code == 200
        headers = {"Authorization": "Bearer s3cret"}
        bare = client.get(PLAYLIST, headers=headers)
        assert bare.status_code == 200 and "token=" not in bare.text  # no token given in the query


def test_hls_off_answers_404_and_an_idle_camera_stops_cutting(
    hls_serve: Callable[..., HlsLive], caplog: pytest.LogCaptureFixture
) -> None:
    off = hls_serve(enabled=False)
    with off.client() as client:
        response = client.get(PLAYLIST)
        assert response.status_code == 404 and response.json()["error"] == "hls_disabled"
    live = hls_serve(segment_s=0.2, idle_stop_s=0.5)
    cam = live.hub.get("cam0")
    assert cam is not None
    with live.client() as client:
        wait_for_segments(client, 1)
        assert cam.video.listener_count == 1  # the fanout, for the segmenter
        assert wait_until(lambda: not cam.video.listener_count, 60, 0.1), "it never let go of the camera"
        assert "cam0" not in live.server.app.state.api._hls
        assert not [r for r in caplog.records if r.levelno >= logging.ERROR]  # it let go cleanly
        assert complete(wait_for_segments(client, 1))  # a new request starts it again
        assert client.get(PLAYLIST.replace("cam0", "nope")).status_code == 404


def test_hls_new_parameter_sets_start_a_new_init_behind_a_discontinuity(
    hls_serve: Callable[..., HlsLive],
) -> None:
    """A resolution change (a new encoder: new SPS/PPS, pts from 0 again) while a player follows."""
    live = hls_serve(segment_s=0.2, playlist_segments=6)
    cam = live.hub.get("cam0")
    assert cam is not None
    stop = threading.Event()
    size = [(WIDTH, HEIGHT)]

    def produce() -> None:  # the camera's frames, from a new encoder whenever the size changes
        encoder: H264Encoder | None = None
        index = 0
        while not stop.is_set():
            if encoder is None or (encoder.width, encoder.height) != size[0]:
                encoder, index = H264Encoder("cam0", *size[0], 30.0, VideoConfig(gop=3)), 0
            image = np.full((size[0][1], size[0][0], 3), (index * 7) % 255, np.uint8)
            for sample in encoder.encode(image, index * PTS_HZ // 30):
                if sample.keyframe and encoder.video_format is not None:
                    cam.video_format = encoder.video_format
                cam.video.publish(sample)
            index += 1
            time.sleep(1 / 30)

    producer = threading.Thread(target=produce, daemon=True)
    with live.client() as client:
        wait_for_segments(client, 2)
        live.feed.stop()  # the synthetic feed stops; this test's encoders take over the camera
        producer.start()

        def two_sizes_listed() -> bool:
            """Segments of the first size followed by segments of the second (asked for at the 6th)."""
            playlist = fetch_playlist(client)
            if len({s.init_section.uri for s in complete(playlist)}) >= 2:
                return True
            if size[0] == (WIDTH, HEIGHT) and playlist.media_sequence >= 6:
                size[0] = (160, 120)
            return False

        try:
            assert wait_until(two_sizes_listed, 120), "no segment of the second size"
        finally:
            stop.set()
            producer.join(5)
        text = client.get(PLAYLIST).text
        playlist = m3u8.loads(text)
        sizes: dict[str, set[tuple[int, int]]] = {}
        for seg in complete(playlist):
            init = client.get(BASE + seg.init_section.uri).content
            frames = decode(init + client.get(BASE + seg.uri).content)
            sizes.setdefault(seg.init_section.uri, set()).update((f.width, f.height) for f in frames)
    assert "#EXT-X-DISCONTINUITY\n" in text
    assert sorted(map(sorted, sizes.values())) == [[(160, 120)], [(WIDTH, HEIGHT)]]


def test_ll_hls_parts_add_up_to_their_segments_and_decode(hls_serve: Callable[..., HlsLive]) -> None:
    live = hls_serve(segment_s=0.5, part_s=0.1, playlist_segments=6, fps=30.0, gop=5)
    with live.client() as client:
        playlist = wait_for_segments(client, 2)
        assert playlist.server_control.can_block_reload == "YES"
        assert playlist.part_inf.part_target == pytest.approx(0.1)
        seg = next(s for s in reversed(complete(playlist)) if s.parts)
        parts = [client.get(BASE + p.uri) for p in seg.parts]
        assert all(r.status_code == 200 for r in parts)
        assert all(p.duration <= 0.1 + 1e-6 for p in seg.parts)
        assert sum(p.duration for p in seg.parts) == pytest.approx(seg.duration, abs=1e-3)
        assert seg.parts[0].independent == "YES" and not any(p.independent for p in seg.parts[1:])
        whole = client.get(BASE + seg.uri).content
        assert b"".join(r.content for r in parts) == whole  # the segment is its parts, joined
        init = client.get(BASE + seg.init_section.uri).content
    frames = decode(init + b"".join(r.content for r in parts))
    assert len(frames) == round(seg.duration * live.fps) and frames[0].key_frame


def test_ll_hls_blocking_reload_and_preload_hint_wait_for_the_part(hls_serve: Callable[..., HlsLive]) -> None:
    live = hls_serve(segment_s=0.5, part_s=0.1, fps=30.0, gop=5)
    with live.client() as client:
        playlist = wait_for_segments(client, 1)
        hint = playlist.preload_hint
        assert hint is not None and hint.hint_type == "PART"
        msn, part = (int(x) for x in hint.uri.removeprefix("part-").removesuffix(".m4s").split("."))
        # ask for the part that is not cut yet: the answer comes once it is
        reloaded = client.get(PLAYLIST, params={"_HLS_msn": msn, "_HLS_part": part})
        assert reloaded.status_code == 200
        text = reloaded.text
        assert f'URI="part-{msn}.{part}.m4s"' in text or f"seg-{msn}.m4s" in text
        hinted = client.get(BASE + playlist.preload_hint.uri)  # fetched before it existed: waits for it
        assert hinted.status_code in (200, 404)  # 404 only if segment {msn} ended first
        if hinted.status_code == 200:
            assert hinted.headers["content-type"] == "video/iso.segment" and hinted.content[4:8] == b"moof"
        too_far = client.get(PLAYLIST, params={"_HLS_msn": msn + 10})
        assert too_far.status_code == 400
        assert client.get(PLAYLIST, params={"_HLS_part": 1}).status_code == 400


def test_ll_hls_off_lists_no_parts(hls_serve: Callable[..., HlsLive]) -> None:
    live = hls_serve(segment_s=0.3, part_s=0)
    with live.client() as client:
        text = client.get(PLAYLIST).text
        playlist = m3u8.loads(text)
    assert "#EXT-X-PART" not in text and "SERVER-CONTROL" not in text and "PRELOAD-HINT" not in text
    assert all(s.uri for s in playlist.segments) and playlist.segments
