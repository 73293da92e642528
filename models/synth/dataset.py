"""Write rendered scenes as a CEPDOF-style COCO dataset: JPEG frames or an H.264 MP4, plus JSON."""

from __future__ import annotations

import json
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from models.synth.scene import Frame, SceneConfig, SceneRenderer

GENERATOR = "occupancy synth"
FORMAT_VERSION = 1


_WORKER: SceneRenderer | None = None


def _init_worker(config: SceneConfig, seed: int) -> None:
    global _WORKER
    cv2.setNumThreads(1)
    _WORKER = SceneRenderer(config, seed=seed)


def _render_in_worker(index: int) -> Frame:
    assert _WORKER is not None
    return _WORKER.render_frame(index)


def frames_of(
    renderer: SceneRenderer, frames: int, sequence: bool, fps: float, workers: int = 1
) -> Iterator[Frame]:
    """``frames`` independent random scenes (rendered by ``workers`` processes, in order), or one
    clip of ``frames`` frames at ``fps``."""
    if sequence:
        yield from renderer.sequence(frames, fps)
    elif workers <= 1 or frames < 4 * workers:
        for i in range(frames):
            yield renderer.render_frame(i)
    else:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(renderer.config, renderer.seed)) as pool:
            yield from pool.imap(_render_in_worker, range(frames), chunksize=2)


def annotation_records(frame: Frame, image_id: str, next_id: int) -> list[dict[str, Any]]:
    """COCO annotation dicts of one frame, ids counting from ``next_id``."""
    out = []
    rows = zip(frame.boxes.tolist(), frame.person_ids.tolist(), frame.visibility.tolist(), strict=True)
    for k, (box, pid, visibility) in enumerate(rows):
        bbox = [round(float(v), 3) for v in box]
        out.append({
            "id": next_id + k,
            "image_id": image_id,
            "bbox": bbox,
            "area": round(bbox[2] * bbox[3], 3),
            "category_id": 1,
            "iscrowd": 0,
            "person_id": int(pid),
            "visibility": round(float(visibility), 3),
            "segmentation": [],
        })  # fmt: skip
    return out


class _VideoWriter:
    """H.264 (libx264, yuv420p) MP4 through PyAV."""

    def __init__(self, path: Path, size: int, fps: float, crf: int = 26) -> None:
        import av

        self.container = av.open(str(path), mode="w")
        rate = Fraction(fps).limit_denominator(1001)
        self.stream = self.container.add_stream("libx264", rate=rate)
        self.stream.width = size
        self.stream.height = size
        self.stream.pix_fmt = "yuv420p"
        self.stream.options = {"crf": str(crf), "preset": "medium", "g": str(max(1, round(fps * 2)))}
        self._av = av

    def write(self, image_bgr: np.ndarray) -> None:
        frame = self._av.VideoFrame.from_ndarray(image_bgr, format="bgr24")
        for packet in self.stream.encode(frame):
            self.container.mux(packet)

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()


def render_dataset(
    out_dir: str | Path | None,
    frames: int = 100,
    size: int = 608,
    seed: int = 0,
    *,
    lighting: str = "mixed",
    people: tuple[int, int] = (1, 15),
    rooms: tuple[str, ...] = (),
    distractors: bool = True,
    jpeg_quality: int | None = None,
    sequence: bool = False,
    fps: float = 10.0,
    video: str | Path | None = None,
    crf: int = 26,
    progress: bool = True,
    prefix: str = "synth",
    workers: int = 1,
) -> Path:
    """Render ``frames`` frames and write them with their CEPDOF-style COCO annotations.

    Without ``video``: ``out_dir/images/<prefix>_000000.jpg ...`` and ``out_dir/annotations.json``.
    A sequence's JSON also has ``lines`` (each door's counting line in the image: ``id``, ``points``
    ``[[x1, y1], [x2, y2]]`` pixels, ``in_side``) and ``crossings`` (every person's true crossing of a
    line: ``line``, ``person_id``, ``direction`` ``in``/``out``, ``image_id``, ``frame``).
    With ``video``: the H.264 MP4 ``video`` and ``<video stem>.json`` beside it (``out_dir`` unused
    unless ``video`` is relative to it: a relative ``video`` is taken as given, from the working dir).

    ``rooms`` limits the room styles (``models.synth.room.STYLES``; empty: all of them).
    ``workers`` > 1 renders independent scenes in that many processes (same output as 1 worker).

    Returns:
        The path of the JSON file.

    Raises:
        ValueError: bad settings (the message says which).
    """
    from tqdm import tqdm

    if frames < 1:
        raise ValueError(f"frames must be at least 1, got {frames}")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    config = SceneConfig(
        size=size,
        lighting=lighting,
        people=people,
        rooms=tuple(rooms),
        distractors=distractors,
        jpeg_quality=jpeg_quality,
    )
    renderer = SceneRenderer(config, seed=seed)
    writer: _VideoWriter | None = None
    if video is not None:
        sequence = True  # a clip is one room with people coming and going
        video = Path(video)
        if video.suffix.lower() != ".mp4":
            raise ValueError(f"{video}: the video must be an .mp4 file")
        if size % 2:
            raise ValueError(f"size must be even for H.264 video, got {size}")
        video.parent.mkdir(parents=True, exist_ok=True)
        json_path = video.with_suffix(".json")
        writer = _VideoWriter(video, size, fps, crf)
    else:
        if out_dir is None:
            raise ValueError("an output folder is needed when no video is written")
        root = Path(out_dir)
        (root / "images").mkdir(parents=True, exist_ok=True)
        json_path = root / "annotations.json"
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    lightings: dict[str, int] = {}
    lines: list[dict[str, Any]] = []
    crossings: list[dict[str, Any]] = []
    try:
        bar = tqdm(frames_of(renderer, frames, sequence, fps, workers), total=frames, unit="frame", disable=not progress,
                   desc="synth")  # fmt: skip
        for i, frame in enumerate(bar):
            if writer is not None:
                assert video is not None
                image_id = f"frame_{i:06d}"
                file_name = f"{video.name}#{i}"
                writer.write(frame.image)
            else:
                image_id = f"{prefix}_{i:06d}"
                file_name = f"images/{image_id}.jpg"
                cv2.imwrite(str(root / file_name), frame.image, [cv2.IMWRITE_JPEG_QUALITY, 95])
            record: dict[str, Any] = {"id": image_id, "file_name": file_name, "width": size, "height": size}
            if sequence:
                record["frame_index"] = i
                record["timestamp_s"] = round(i / fps, 4)
            info = dict(frame.info)
            if sequence:  # the clip's door lines once, its true crossings in one list (see doc below)
                lines = info.pop("lines", lines)
                crossings.extend({**c, "image_id": image_id, "frame": i} for c in info.pop("crossings", []))
            record["render"] = info
            images.append(record)
            annotations.extend(annotation_records(frame, image_id, len(annotations) + 1))
            name = str(frame.info.get("lighting", ""))
            lightings[name] = lightings.get(name, 0) + 1
    finally:
        if writer is not None:
            writer.close()
    info = {
        "generator": GENERATOR,
        "format_version": FORMAT_VERSION,
        "seed": seed,
        "size": size,
        "frames": frames,
        "lighting": lighting,
        "lighting_counts": lightings,
        "people": list(people),
        "rooms": list(rooms) or None,
        "distractors": distractors,
        "jpeg_quality": jpeg_quality,
        "sequence": sequence,
        "fps": fps if sequence else None,
        "video": None if video is None else Path(video).name,
        "box_convention": "[cx, cy, w, h, degrees clockwise], h along the body, angle radial about the principal point",
        "visibility": "share of the box's pixels that show its person (under 1 even unoccluded: the box's corners show background)",
    }
    doc = {
        "images": images,
        "annotations": annotations,
        "categories": [{"id": 1, "name": "person"}],
        "info": info,
    }
    if sequence:
        doc["lines"] = lines  # each door's counting line in the image (models.track.Line's terms)
        doc["crossings"] = crossings  # every true crossing: line, person_id, direction, image_id, frame
    json_path.write_text(json.dumps(doc, separators=(",", ":")))
    return json_path
