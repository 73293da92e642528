"""Annotation files pass the dataset reader; videos decode; sequences keep person ids."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

from models.data.formats import load_dataset
from models.synth.scene import SceneConfig, SceneRenderer


def test_annotations_pass_the_reader_and_match_the_schema(small_dataset: Path) -> None:
    doc = json.loads(small_dataset.read_text())
    assert doc["categories"] == [{"id": 1, "name": "person"}]
    assert doc["info"]["seed"] == 3 and doc["info"]["generator"] == "occupancy synth"
    assert len(doc["images"]) == 4
    for im in doc["images"]:
        assert isinstance(im["id"], str) and im["width"] == im["height"] == 256
        assert (small_dataset.parent / im["file_name"]).is_file()
    ids = [a["id"] for a in doc["annotations"]]
    assert len(ids) == len(set(ids)) > 0
    for a in doc["annotations"]:
        assert a["category_id"] == 1 and a["iscrowd"] == 0 and a["segmentation"] == []
        assert len(a["bbox"]) == 5 and abs(a["area"] - a["bbox"][2] * a["bbox"][3]) < 0.01
        assert isinstance(a["person_id"], int)
        assert 0.08 <= a["visibility"] <= 1.0  # boxes under 8 % visible are dropped
    dataset = load_dataset(small_dataset)
    assert len(dataset) == 4 and dataset.num_annotations == len(doc["annotations"])
    first = dataset.images[0]
    assert dataset.image_path(first).is_file()
    assert dataset.boxes(first.id).shape[1] == 5


def test_video_decodes_to_the_right_frames(small_video: Path) -> None:
    import av

    assert small_video.name == "clip.json"
    with av.open(str(small_video.with_suffix(".mp4"))) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(stream)]
    assert len(frames) == 12
    assert all(f.shape == (256, 256, 3) for f in frames)
    dataset = load_dataset(small_video)
    assert [im.id for im in dataset.images] == [f"frame_{i:06d}" for i in range(12)]
    doc = json.loads(small_video.read_text())
    assert doc["info"]["sequence"] is True and doc["info"]["fps"] == 8.0


def test_people_keep_their_ids_and_move_smoothly_in_a_sequence() -> None:
    frames = list(SceneRenderer(SceneConfig(size=256, people=(3, 5)), seed=9).sequence(20, fps=10))
    seen_twice = 0
    for prev, cur in itertools.pairwise(frames):
        prev_by_id = dict(zip(prev.person_ids.tolist(), prev.boxes, strict=True))
        for pid, box in zip(cur.person_ids.tolist(), cur.boxes, strict=True):
            if pid in prev_by_id:
                seen_twice += 1
                # 0.1 s apart: a walking person moves a few pixels, not across the room
                assert np.hypot(*(box[:2] - prev_by_id[pid][:2])) < 30
    assert seen_twice >= 20
