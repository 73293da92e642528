"""The pipeline for a set of cameras: one ``DetectWorker`` for all (and a ``TeacherWorker`` beside it
under ``model.detector: auto``), one ``CameraOutput`` each."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

from service.config.model import CameraConfig, ModelConfig, VideoConfig
from service.counting import CameraCounting, FloorTeacher
from service.hub import Hub
from service.pipeline.count import MedianSmoother
from service.pipeline.detect import BatchDetector, CameraSlot, DetectWorker, SnapshotSink
from service.pipeline.output import CameraOutput
from service.pipeline.teacher import TeacherWorker
from service.sources.frame import LatestFrame
from service.sources.priority import FRAME_PATH_NICE


class Pipeline:
    """Wires each camera's mailbox to the detection worker and to its output thread.

    ``mailbox(camera_id)`` is the ``LatestFrame`` the camera's source must put frames into.
    """

    def __init__(
        self,
        cameras: Sequence[CameraConfig],
        hub: Hub,
        detector: BatchDetector,
        model: ModelConfig,
        video: VideoConfig,
        *,
        sinks: Sequence[SnapshotSink] = (),
        nice: int = FRAME_PATH_NICE,
        camera_detectors: dict[str, BatchDetector] | None = None,
        line_totals: dict[str, dict[str, tuple[int, int]]] | None = None,
        teacher: FloorTeacher | None = None,
        countings: dict[str, CameraCounting] | None = None,
    ) -> None:
        """``camera_detectors`` maps a camera id to its own detector (cameras with their own weights);
        ``line_totals`` gives each camera's stored ``{line: (in, out)}`` totals to start from;
        ``teacher`` and ``countings`` (each auto camera's lifecycle) start the teacher worker."""
        self.wake = threading.Event()
        self.teacher_wake = threading.Event()
        self.slots: list[CameraSlot] = []
        for camera in cameras:
            cam = hub.get(camera.id)
            if cam is None:
                raise KeyError(f"camera {camera.id} is not on the hub")
            self.slots.append(
                CameraSlot(
                    config=camera,
                    cam=cam,
                    mailbox=LatestFrame(on_put=self._new_frame),
                    smoother=MedianSmoother(model.smoothing_window),
                    min_interval_s=1.0 / model.detect_hz if model.detect_hz else 0.0,
                    detector_key=camera.id if camera.id in (camera_detectors or {}) else "",
                    line_totals=dict((line_totals or {}).get(camera.id, {})),
                    counting=(countings or {}).get(camera.id),
                )
            )
        gate = model.max_carry_s, model.min_change
        self.detect = DetectWorker(
            detector, self.slots, sinks=sinks, wake=self.wake, detectors=dict(camera_detectors or {}),
            max_carry_s=gate[0], min_change=gate[1],
        )  # fmt: skip
        self.teacher: TeacherWorker | None = None
        if teacher is not None:
            self.teacher = TeacherWorker(
                teacher, self.slots, self.detect, model.auto, sinks=sinks, wake=self.teacher_wake,
                max_carry_s=gate[0], min_change=gate[1],
            )  # fmt: skip
        self.outputs = [CameraOutput(slot, video, nice=nice) for slot in self.slots]

    def _new_frame(self) -> None:
        self.wake.set()
        self.teacher_wake.set()

    @property
    def workers(self) -> list[DetectWorker]:
        """The detection threads: the SARM worker, then the teacher worker when there is one."""
        return [self.detect] if self.teacher is None else [self.detect, self.teacher]

    def mailbox(self, camera_id: str) -> LatestFrame:
        for slot in self.slots:
            if slot.config.id == camera_id:
                return slot.mailbox
        raise KeyError(camera_id)

    def start(self) -> None:
        for worker in self.workers:
            worker.start()
        for output in self.outputs:
            output.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Tell every thread to stop and wait up to ``timeout`` seconds in all for them."""
        for worker in self.workers:
            worker.stop()
        for output in self.outputs:
            output.stop()
        for slot in self.slots:
            slot.mailbox.close()
        self.join(timeout)

    def join(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        for worker in self.workers:
            worker.join(max(0.0, deadline - time.monotonic()))
        for output in self.outputs:
            output.join(max(0.0, deadline - time.monotonic()))
        return not self.alive_threads()

    def alive_threads(self) -> list[str]:
        threads = [*(w._thread for w in self.workers), *(o._thread for o in self.outputs)]
        return [t.name for t in threads if t.is_alive()]
