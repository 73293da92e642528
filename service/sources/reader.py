"""One reader thread per camera: open, decode, pace, hand on the latest frame, reconnect on failure."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from clients.backoff import Backoff
from service.config.model import CameraConfig
from service.errors import SourceError
from service.hub import CameraHub
from service.sources.frame import Frame, LatestFrame
from service.sources.kinds import SourceKind, is_hls, is_live, source_kind
from service.sources.priority import FRAME_PATH_NICE, lower_current_thread
from service.sources.redact import redact_text, redact_url, url_secrets
from service.sources.streams import FrameStream, StallError, open_stream
from service.types import CameraState, CameraStatus
from service.worker import Worker

log = logging.getLogger(__name__)

FILE_MAX_FAILURES = 3
"""Failed opens in a row after which a file or image sequence is ``failed`` (unless configured)."""
BACKOFF_RESET_AFTER_S = 10.0
"""Seconds of frames after which an opened source's reconnect delays start over from
``reconnect_min_s``; a source that fails sooner (a camera that drops every few seconds) goes on
backing off instead of being redialled every second."""
STARTING_GRACE_S = 1.0
"""A camera without a first state ``open_timeout_s`` plus this many seconds after its reader started is
``stalled`` (the open should have given up by then; the grace lets the reader report that itself)."""

Opener = Callable[[CameraConfig, SourceKind, int], FrameStream]

STOP_REQUESTED = "stop requested"
"""The ``detail`` of the ``stopped`` state after ``stop()`` (``"end of file"`` at the end of a file)."""


def state_message(camera: str, state: CameraState, detail: str = "") -> str:
    """The log line for a state change: ``camera demo: stopped (stop requested)``.

    The detail says why, in brackets, and is left out when empty; the state is never repeated.
    """
    return f"camera {camera}: {state.value}" + (f" ({detail})" if detail else "")


class SourceReader(Worker):
    """Reads one camera in its own thread and puts each frame into ``mailbox`` (latest only).

    States go to ``cam.status`` when they change: ``starting`` -> ``streaming``; no frame for
    ``stall_timeout_s`` -> ``stalled``; waiting to reopen -> ``reconnecting`` (delays from
    ``Backoff``: ``reconnect_min_s`` doubling up to ``reconnect_max_s``, with jitter, never zero);
    ``failed`` after ``max_failures`` failed opens in a row; ``stopped`` at the end of a file that does
    not loop or on ``stop()``; no state at all ``open_timeout_s`` + ``STARTING_GRACE_S`` after the start
    (an open that does not give up) -> ``stalled``. The delays start over once an opening has delivered frames for
    ``backoff_reset_after_s`` seconds. Files and image sequences are paced at their own frame rate; live
    sources are read as fast as they deliver. ``camera.fps`` caps the rate by skipping frames before
    colour conversion.
    """

    def __init__(
        self,
        camera: CameraConfig,
        cam: CameraHub,
        mailbox: LatestFrame,
        *,
        work_side: int,
        opener: Opener = open_stream,
        backoff: Backoff | None = None,
        nice: int = FRAME_PATH_NICE,
        backoff_reset_after_s: float = BACKOFF_RESET_AFTER_S,
    ) -> None:
        self.camera, self.cam, self.mailbox = camera, cam, mailbox
        self.work_side = work_side
        self.nice = nice
        self.kind = source_kind(camera.source)
        self.live = is_live(self.kind)
        self.paced = not self.live or is_hls(camera.source)
        """Frames are handed on at their media time (files, image sequences, HLS playlists)."""
        self.max_failures = camera.max_failures or (None if self.live else FILE_MAX_FAILURES)
        self._opener = opener
        self.backoff = backoff or Backoff(camera.reconnect_min_s, camera.reconnect_max_s)
        self.backoff_reset_after_s = backoff_reset_after_s
        self._secrets = url_secrets(camera.source)
        self.display_source = redact_url(camera.source)
        super().__init__(f"source-{camera.id}")
        self._index = 0
        self._delivered = False
        self._state_lock = threading.RLock()
        self._started_at = 0.0
        """``time.monotonic()`` when the thread started (0 before)."""
        self.last_frame_at = 0.0
        """``time.monotonic()`` of the last frame handed on (0 before the first)."""
        self._last_state: tuple[CameraState, str] | None = None
        self.delays: list[float] = []
        """Every reconnect delay waited, in seconds (the last 100)."""

    # -- life cycle ---------------------------------------------------------------------------
    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    # -- states -------------------------------------------------------------------------------
    @property
    def state(self) -> CameraState | None:
        return self._last_state[0] if self._last_state else None

    def check_stall(self, now: float | None = None) -> bool:
        """Mark the camera ``stalled`` if it streams but no frame came for ``stall_timeout_s``.

        Called by ``StallWatchdog`` (a read blocked inside FFmpeg cannot report it itself); the
        blocked read gives up on its own timeout and the reader then reconnects.
        """
        now = time.monotonic() if now is None else now
        if self._stuck_starting(now):
            return True
        timeout = self.camera.stall_timeout_s
        if self.state is CameraState.STREAMING and self.last_frame_at and now - self.last_frame_at > timeout:
            self._set_state(CameraState.STALLED, f"no frame for {timeout:g} s")
            return True
        return False

    def _stuck_starting(self, now: float) -> bool:
        """Mark the camera ``stalled`` if it has had no state (no frame, no failed open) for
        ``open_timeout_s`` plus ``STARTING_GRACE_S`` since the reader started: an open that does not
        give up (a FIFO without a writer, a driver that blocks) must not look like a camera starting."""
        limit = self.camera.open_timeout_s + STARTING_GRACE_S
        if not self._started_at or now - self._started_at <= limit:
            return False
        with self._state_lock:  # the reader may report its first state meanwhile
            if self._last_state is not None:
                return False
            self._set_state(
                CameraState.STALLED,
                f"no frame {limit:g} s after starting, and the open did not give up at open_timeout_s",
            )
            return True

    def _set_state(self, state: CameraState, detail: str = "") -> None:
        detail = redact_text(detail, self._secrets)
        with self._state_lock:  # the watchdog thread sets states too; keep their order
            if self._last_state == (state, detail):
                return
            self._last_state = (state, detail)
            level = (
                logging.WARNING
                if state in (CameraState.RECONNECTING, CameraState.STALLED, CameraState.FAILED)
                else logging.INFO
            )
            log.log(level, "%s", state_message(self.camera.id, state, detail))
            self.cam.status.publish(
                CameraStatus(
                    self.camera.id, state, time.time(), detail=detail, reconnects=self.cam.counters.reconnects
                )
            )

    # -- the thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        self._started_at = time.monotonic()
        lower_current_thread(self.nice)
        failures = 0
        try:
            while not self._stop.is_set():
                self._delivered = False
                try:
                    ended = self._read_once()
                    if self._stop.is_set():
                        break
                    if not self._delivered:
                        raise SourceError("source ended without a frame")
                    if not self.live and not self.camera.loop:
                        self._set_state(CameraState.STOPPED, "end of file")
                        return
                    if not self.live and ended:
                        continue  # loop: play again from the start
                    raise SourceError("stream ended")
                except SourceError as err:
                    if self._stop.is_set():
                        break
                    failures = 0 if self._delivered else failures + 1
                    if isinstance(err, StallError):
                        self._set_state(CameraState.STALLED, str(err))
                    if self.max_failures is not None and failures >= self.max_failures:
                        self._set_state(CameraState.FAILED, f"{err} (gave up after {failures} tries)")
                        return
                    delay = self.backoff.next()
                    self.delays = [*self.delays[-99:], delay]
                    self.cam.counters.reconnects += 1
                    self._set_state(CameraState.RECONNECTING, f"{err}; retry in {delay:.1f} s")
                    if self._stop.wait(delay):
                        break
        except Exception:  # a bug must not take the daemon down: say so and mark the camera failed
            log.exception("camera %s: reader crashed", self.camera.id)
            self._set_state(CameraState.FAILED, "internal error in the reader (see the log)")
            return
        self._set_state(CameraState.STOPPED, STOP_REQUESTED)

    def _read_once(self) -> bool:
        """Open and read until the end (True) or ``stop()`` (False); ``SourceError`` on failure.

        ``self._delivered`` tells whether this opening produced a frame.
        """
        stream = self._opener(self.camera, self.kind, self.work_side)
        counters = self.cam.counters
        anchor: tuple[float, float] | None = None  # (monotonic, media time) for pacing files
        bad_seen = 0
        opened_frames = 0
        first_frame_at: float | None = None  # of this opening; the backoff resets after a while
        try:
            for image, size, media_time in stream.frames():
                if self._stop.is_set():
                    return False
                if stream.bad_frames != bad_seen:
                    counters.bad_frames += stream.bad_frames - bad_seen
                    bad_seen = stream.bad_frames
                now = time.monotonic()
                if media_time is None and self.paced and stream.fps:
                    media_time = opened_frames / stream.fps  # raw H.264 has no timestamps: pace by rate
                opened_frames += 1
                if self.paced and media_time is not None:
                    if anchor is None or media_time < anchor[1]:
                        anchor = (now, media_time)
                    due = anchor[0] + (media_time - anchor[1])
                    if due - now > 0 and self._stop.wait(due - now):
                        return False
                    elif now - due > 1.0:  # far behind (slow machine): re-anchor rather than burst
                        anchor = (now, media_time)
                    now = time.monotonic()
                self._delivered = True
                if first_frame_at is None:
                    first_frame_at = now
                elif self.backoff.attempt and now - first_frame_at >= self.backoff_reset_after_s:
                    self.backoff.reset()  # streamed for a while: the next outage starts at the minimum
                if self.state is not CameraState.STREAMING:  # first frame, or frames again after a stall
                    self._set_state(CameraState.STREAMING, self.display_source)
                self.last_frame_at = now
                width = size[0]
                frame = Frame(
                    image=image,
                    index=self._index,
                    arrival=now,
                    timestamp=time.time(),
                    scale=width / image.shape[1],
                    original_size=size,
                    source_fps=stream.fps,
                )
                self._index += 1
                counters.frames_in += 1
                before = self.mailbox.dropped
                self.mailbox.put(frame)
                counters.frames_dropped += self.mailbox.dropped - before
                self.cam.frame_rate.tick(now)
            return True
        finally:
            if stream.bad_frames != bad_seen:
                counters.bad_frames += stream.bad_frames - bad_seen
            stream.close()
