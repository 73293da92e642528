"""Dataset and detection file formats of the CEPDOF family (CEPDOF, MW-R, HABBOF).

Readers refuse a malformed file with ``DataError(file, item, problem)``, for example
``gt.json: annotations[12].bbox: expected 5 numbers [cx, cy, w, h, deg], got 4``. Writers are atomic:
they write a temporary file in the target's folder and ``os.replace`` it, so a failed write leaves the
old file (or none) and never half a file.

Formats:

* **COCO-style JSON** (CEPDOF, MW-R, the synthetic renderer)::

      {"images": [{"id": "Lunch1_000001", "file_name": "Lunch1_000001.jpg", "width": 2048,
                   "height": 2048}, ...],
       "annotations": [{"image_id": "Lunch1_000001", "bbox": [cx, cy, w, h, deg],
                        "iscrowd": 0, "ignore": 0, "person_id": 3, "category_id": 1}, ...],
       "categories": [{"id": 1, "name": "person"}]}

  Image ids may be strings or integers. ``iscrowd``, ``ignore``, ``person_id``, ``id``, ``area``,
  ``segmentation`` and ``category_id`` are optional (``area``/``segmentation`` are not used: the
  area of a rotated box is ``w * h``).
* **HABBOF folders**: each frame ``XXXXXX.jpg`` has ``XXXXXX.txt`` with one line per person,
  ``person cx cy w h angle``: the same centre/size/clockwise-degree convention as the JSON files
  (the HABBOF-to-COCO converters copy the five numbers unchanged into ``bbox``). The image id is
  the file stem (a string); width and height come from the JPEG header (0 when the image is absent).
* **Detections** (the CEPDOF results format, also ``occupancy detect --json``)::

      [{"image_id": "Lunch1_000001", "bbox": [cx, cy, w, h, deg], "score": 0.93}, ...]

Boxes are ``[cx, cy, w, h, degrees clockwise]`` in image pixels (``models.boxes``).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from models.boxes import BOX_DIM
from models.errors import DataError
from models.files import atomic_write

ImageId = str | int
"""An image id as the file spells it: a string or an integer (never a bool or a float)."""

PERSON_CATEGORY: dict[str, Any] = {"id": 1, "name": "person", "supercategory": "person"}
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


@dataclass(frozen=True)
class ImageRecord:
    """One image of a dataset; ``width``/``height`` in pixels, 0 when unknown."""

    id: ImageId
    file_name: str
    width: int
    height: int


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """One annotated person.

    ``bbox`` is a float64 ``[5]`` array ``[cx, cy, w, h, degrees clockwise]``. ``iscrowd`` marks a
    region of several people (matched by intersection over the detection's area, any number of
    times); ``ignore`` marks a person that neither counts as missed nor makes a detection wrong.
    ``score`` is the labeller's confidence for pseudo-labels (``occupancy label``), None for human labels.
    """

    image_id: ImageId
    bbox: np.ndarray
    iscrowd: bool = False
    ignore: bool = False
    person_id: int | None = None
    id: int | str | None = None
    score: float | None = None


@dataclass(frozen=True, eq=False)
class DetectionRecord:
    """One detection: float64 ``[5]`` ``bbox`` ``[cx, cy, w, h, degrees clockwise]`` and its score."""

    image_id: ImageId
    bbox: np.ndarray
    score: float


@dataclass
class Dataset:
    """Images and their annotations, in file order.

    ``annotations_by_image`` has a (possibly empty) list for every image id in ``images``.
    ``source_path`` is the JSON file or HABBOF folder it was read from (None if built in memory).
    Treat it as read-only once built (it indexes the images by id).
    """

    images: list[ImageRecord]
    annotations_by_image: dict[ImageId, list[GroundTruth]]
    source_path: Path | None = None
    _by_id: dict[ImageId, ImageRecord] = field(init=False, repr=False)
    _loose: dict[str, ImageId] | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        self._by_id = {image.id: image for image in self.images}
        for image in self.images:
            self.annotations_by_image.setdefault(image.id, [])

    def __len__(self) -> int:
        return len(self.images)

    @property
    def num_annotations(self) -> int:
        return sum(len(anns) for anns in self.annotations_by_image.values())

    def image(self, image_id: ImageId) -> ImageRecord:
        """The image with this id (``KeyError`` if there is none)."""
        return self._by_id[image_id]

    def boxes(self, image_id: ImageId) -> np.ndarray:
        """``[K, 5]`` float64 boxes of one image's annotations (all of them, crowd/ignored too)."""
        anns = self.annotations_by_image.get(image_id, [])
        if not anns:
            return np.zeros((0, BOX_DIM))
        return np.stack([a.bbox for a in anns])

    def image_dir_candidates(self) -> list[Path]:
        """Folders where the images may be, most likely first.

        Beside the JSON file; CEPDOF's layout ``<root>/annotations/<Seq>.json`` with images in
        ``<root>/<Seq>/``; a folder named like the JSON file beside it; the HABBOF folder itself.
        """
        src = self.source_path
        if src is None:
            return [Path.cwd()]
        if src.is_dir():
            return [src]
        return [src.parent, src.parent.parent / src.stem, src.parent / src.stem]

    def resolve_image_dir(self, image_dir: str | os.PathLike[str] | None = None) -> Path:
        """The folder holding the images: ``image_dir`` if given, else the first candidate that
        holds the first image; raises ``DataError`` when no candidate does."""
        if image_dir is not None:
            return Path(image_dir)
        candidates = self.image_dir_candidates()
        if not self.images:
            return candidates[0]
        first = self.images[0].file_name
        for folder in candidates:
            if (folder / first).is_file():
                return folder
        tried = ", ".join(str(c) for c in candidates)
        raise DataError(str(self.source_path), f"images[0].file_name {first!r}", f"not found in {tried}")

    def image_path(
        self, image: ImageRecord | ImageId, image_dir: str | os.PathLike[str] | None = None
    ) -> Path:
        """Path of one image file (see ``resolve_image_dir``)."""
        record = image if isinstance(image, ImageRecord) else self.image(image)
        return self.resolve_image_dir(image_dir) / record.file_name

    def match_image_id(self, key: Any) -> ImageId | None:
        """The dataset's id for a detection's ``image_id``: the same value; else the one image
        whose id prints the same (``1`` vs ``"1"``); else the one image whose file stem it is
        (``occupancy detect`` names images by stem). None if nothing matches."""
        if isinstance(key, (str, int)) and not isinstance(key, bool) and key in self._by_id:
            return key
        return self._loose_ids().get(str(key))

    def _loose_ids(self) -> dict[str, ImageId]:
        if self._loose is not None:
            return self._loose
        seen: dict[str, list[ImageId]] = {}
        for image in self.images:
            seen.setdefault(str(image.id), []).append(image.id)
        for image in self.images:
            stem = Path(image.file_name).stem
            if stem not in seen:
                seen.setdefault("\0" + stem, []).append(image.id)
        loose: dict[str, ImageId] = {}
        for key, ids in seen.items():
            if len(set(ids)) == 1:
                loose[key.lstrip("\0")] = ids[0]
        self._loose = loose
        return loose


# ---------------------------------------------------------------------------------------- readers


def load_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read a COCO-style JSON dataset (CEPDOF, MW-R, synthetic) or a HABBOF folder of text files."""
    p = Path(path)
    if p.is_dir():
        return _load_habbof(p)
    doc = _read_json(p)
    src = str(p)
    if not isinstance(doc, dict):
        raise DataError(src, "", f"expected a JSON object with 'images' and 'annotations', got {_kind(doc)}")
    images_raw = _require(doc, "images", list, src, "")
    anns_raw = _require(doc, "annotations", list, src, "")
    category_ids = _category_ids(doc.get("categories"), src)

    images: list[ImageRecord] = []
    seen: dict[ImageId, int] = {}
    for i, raw in enumerate(images_raw):
        item = f"images[{i}]"
        if not isinstance(raw, dict):
            raise DataError(src, item, f"expected an object, got {_kind(raw)}")
        image_id = _image_id(raw, src, item)
        if image_id in seen:
            raise DataError(
                src, f"{item}.id", f"duplicate image id {image_id!r} (also images[{seen[image_id]}])"
            )
        seen[image_id] = i
        file_name = raw.get("file_name", raw.get("file", None))
        if file_name is None:
            file_name = f"{image_id}.jpg"
        if not isinstance(file_name, str) or not file_name:
            raise DataError(src, f"{item}.file_name", f"expected a non-empty string, got {file_name!r}")
        width = _size(raw, "width", src, item)
        height = _size(raw, "height", src, item)
        images.append(ImageRecord(image_id, file_name, width, height))

    by_image: dict[ImageId, list[GroundTruth]] = {image.id: [] for image in images}
    for j, raw in enumerate(anns_raw):
        item = f"annotations[{j}]"
        if not isinstance(raw, dict):
            raise DataError(src, item, f"expected an object, got {_kind(raw)}")
        image_id = _image_id(raw, src, item, key="image_id")
        if image_id not in by_image:
            raise DataError(src, f"{item}.image_id", f"unknown image id {image_id!r} (not in 'images')")
        if category_ids is not None and "category_id" in raw and raw["category_id"] not in category_ids:
            raise DataError(src, f"{item}.category_id", f"unknown category {raw['category_id']!r}")
        bbox = _bbox(raw, src, item)
        person_id = raw.get("person_id")
        if person_id is not None and (not isinstance(person_id, int) or isinstance(person_id, bool)):
            raise DataError(src, f"{item}.person_id", f"expected an integer or null, got {person_id!r}")
        ann_id = raw.get("id")
        if ann_id is not None and (isinstance(ann_id, bool) or not isinstance(ann_id, (int, str))):
            raise DataError(src, f"{item}.id", f"expected an integer or a string, got {ann_id!r}")
        score = _number(raw, "score", src, item) if raw.get("score") is not None else None
        if score is not None and not 0.0 <= score <= 1.0:
            raise DataError(src, f"{item}.score", f"expected a number in [0, 1], got {score!r}")
        by_image[image_id].append(
            GroundTruth(
                image_id=image_id,
                bbox=bbox,
                iscrowd=_flag(raw, "iscrowd", src, item),
                ignore=_flag(raw, "ignore", src, item),
                person_id=person_id,
                id=ann_id,
                score=score,
            )
        )
    return Dataset(images, by_image, p)


def load_detections(path: str | os.PathLike[str]) -> list[DetectionRecord]:
    """Read detections in the CEPDOF results format (a JSON list), in file order."""
    p = Path(path)
    doc = _read_json(p)
    src = str(p)
    if not isinstance(doc, list):
        raise DataError(src, "", f"expected a JSON list of detections, got {_kind(doc)}")
    records: list[DetectionRecord] = []
    for i, raw in enumerate(doc):
        item = f"[{i}]"
        if not isinstance(raw, dict):
            raise DataError(src, item, f"expected an object, got {_kind(raw)}")
        image_id = _image_id(raw, src, item, key="image_id")
        bbox = _bbox(raw, src, item)
        score = _number(raw, "score", src, item)
        records.append(DetectionRecord(image_id, bbox, score))
    return records


def _load_habbof(folder: Path) -> Dataset:
    label_files = sorted(folder.glob("*.txt"))
    if not label_files:
        raise DataError(str(folder), "", "a HABBOF folder needs per-frame .txt files; found none")
    images: list[ImageRecord] = []
    by_image: dict[ImageId, list[GroundTruth]] = {}
    for txt in label_files:
        src = str(txt)
        image_file = next((txt.with_suffix(s) for s in IMAGE_SUFFIXES if txt.with_suffix(s).is_file()), None)
        width, height = _image_size(image_file) if image_file is not None else (0, 0)
        file_name = image_file.name if image_file is not None else txt.stem + ".jpg"
        image_id: ImageId = txt.stem
        anns: list[GroundTruth] = []
        try:
            lines = txt.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as err:
            raise DataError(src, "", f"cannot read: {err}") from err
        for n, line in enumerate(lines, start=1):
            parts = line.split()
            if not parts:
                continue
            item = f"line {n}"
            if len(parts) != 6:
                raise DataError(src, item, f"expected 'person cx cy w h angle' (6 fields), got {len(parts)}")
            try:
                values = [float(v) for v in parts[1:]]
            except ValueError:
                raise DataError(
                    src, item, f"expected numbers after the class name, got {parts[1:]}"
                ) from None
            bbox = _check_box(values, src, item)
            anns.append(GroundTruth(image_id=image_id, bbox=bbox))
        images.append(ImageRecord(image_id, file_name, width, height))
        by_image[image_id] = anns
    return Dataset(images, by_image, folder)


def _image_size(path: Path) -> tuple[int, int]:
    from PIL import Image  # reads the header only

    try:
        with Image.open(path) as im:
            return int(im.width), int(im.height)
    except OSError as err:
        raise DataError(str(path), "", f"cannot read the image header: {err}") from err


# ---------------------------------------------------------------------------------------- writers


def detection_dicts(records: Iterable[DetectionRecord], source: str = "detections") -> list[dict[str, Any]]:
    """Detections as CEPDOF results objects ``{"image_id", "bbox", "score"}`` (plain floats);
    a record with a non-finite or wrongly sized box or score raises ``DataError`` naming ``source``."""
    out = []
    for i, r in enumerate(records):
        bbox = [float(v) for v in np.asarray(r.bbox, dtype=np.float64).reshape(-1)]
        if len(bbox) != BOX_DIM or not all(math.isfinite(v) for v in bbox) or not math.isfinite(r.score):
            raise DataError(source, f"[{i}]", f"not a finite 5-number box and score: {bbox}, {r.score}")
        image_id = int(r.image_id) if isinstance(r.image_id, np.integer) else r.image_id
        if isinstance(image_id, bool) or not isinstance(image_id, (str, int)):
            raise DataError(source, f"[{i}].image_id", f"expected a string or an integer, got {image_id!r}")
        out.append({"image_id": image_id, "bbox": bbox, "score": float(r.score)})
    return out


def write_detections(path: str | os.PathLike[str], records: Iterable[DetectionRecord]) -> None:
    """Write detections in the CEPDOF results format, atomically."""
    _atomic_write_json(Path(path), detection_dicts(records, str(path)))


def dataset_dict(dataset: Dataset) -> dict[str, Any]:
    """A dataset as the COCO-style JSON object that ``load_dataset`` reads back."""
    images = [
        {"id": im.id, "file_name": im.file_name, "width": im.width, "height": im.height}
        for im in dataset.images
    ]
    annotations = []
    next_id = 1
    for im in dataset.images:
        for gt in dataset.annotations_by_image.get(im.id, []):
            bbox = [float(v) for v in gt.bbox]
            ann: dict[str, Any] = {
                "id": gt.id if gt.id is not None else next_id,
                "image_id": im.id,
                "category_id": PERSON_CATEGORY["id"],
                "bbox": bbox,
                "area": bbox[2] * bbox[3],
                "iscrowd": int(gt.iscrowd),
                "ignore": int(gt.ignore),
                "segmentation": [],
            }
            if gt.person_id is not None:
                ann["person_id"] = gt.person_id
            if gt.score is not None:
                ann["score"] = gt.score
            annotations.append(ann)
            next_id += 1
    return {"images": images, "annotations": annotations, "categories": [dict(PERSON_CATEGORY)]}


def write_dataset(path: str | os.PathLike[str], dataset: Dataset) -> None:
    """Write a dataset as CEPDOF-style JSON, atomically."""
    _atomic_write_json(Path(path), dataset_dict(dataset))


def _atomic_write_json(path: Path, doc: Any) -> None:
    try:
        text = json.dumps(doc, allow_nan=False)
    except ValueError as err:
        raise DataError(str(path), "", f"refusing to write non-finite numbers: {err}") from err
    atomic_write(path, lambda fh: fh.write(text), binary=False)


# ---------------------------------------------------------------------------------------- checks


def _read_json(path: Path) -> Any:
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(src, "", "no such file") from None
    except IsADirectoryError:
        raise DataError(src, "", "is a folder, expected a JSON file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(src, "", f"cannot read: {err}") from err
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise DataError(src, f"line {err.lineno} column {err.colno}", f"not valid JSON: {err.msg}") from None


def _kind(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", type(None): "null", bool: "a boolean"}.get(
        type(value), "a number"
    )


def _require(doc: Mapping[str, Any], key: str, kind: type, src: str, item: str) -> Any:
    where = f"{item}.{key}" if item else key
    if key not in doc:
        raise DataError(src, item or "(top level)", f"missing key {key!r}")
    value = doc[key]
    if not isinstance(value, kind):
        raise DataError(
            src, where, f"expected {'a list' if kind is list else kind.__name__}, got {_kind(value)}"
        )
    return value


def _image_id(raw: Mapping[str, Any], src: str, item: str, key: str = "id") -> ImageId:
    if key not in raw:
        raise DataError(src, item, f"missing key {key!r}")
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise DataError(src, f"{item}.{key}", f"expected a string or an integer image id, got {value!r}")
    return value


def _size(raw: Mapping[str, Any], key: str, src: str, item: str) -> int:
    value = raw.get(key, 0)
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise DataError(src, f"{item}.{key}", f"expected a non-negative integer, got {value!r}")
    return value


def _flag(raw: Mapping[str, Any], key: str, src: str, item: str) -> bool:
    value = raw.get(key, 0)
    if value in (0, 1) and not isinstance(value, float):
        return bool(value)
    raise DataError(src, f"{item}.{key}", f"expected 0, 1, true or false, got {value!r}")


def _number(raw: Mapping[str, Any], key: str, src: str, item: str) -> float:
    if key not in raw:
        raise DataError(src, item, f"missing key {key!r}")
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DataError(src, f"{item}.{key}", f"expected a number, got {value!r}")
    if not math.isfinite(value):
        raise DataError(src, f"{item}.{key}", f"expected a finite number, got {value!r}")
    return float(value)


def _bbox(raw: Mapping[str, Any], src: str, item: str) -> np.ndarray:
    if "bbox" not in raw:
        raise DataError(src, item, "missing key 'bbox'")
    value = raw["bbox"]
    where = f"{item}.bbox"
    if not isinstance(value, list):
        raise DataError(src, where, f"expected a list [cx, cy, w, h, deg], got {_kind(value)}")
    if len(value) != BOX_DIM:
        raise DataError(src, where, f"expected 5 numbers [cx, cy, w, h, deg], got {len(value)}")
    for k, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise DataError(src, f"{where}[{k}]", f"expected a number, got {v!r}")
    return _check_box(value, src, where)


def _check_box(values: Sequence[float], src: str, where: str) -> np.ndarray:
    box = np.asarray(values, dtype=np.float64)
    if not np.isfinite(box).all():
        raise DataError(src, where, f"non-finite number in {list(values)}")
    if box[2] < 0 or box[3] < 0:
        raise DataError(src, where, f"negative size w={box[2]:g}, h={box[3]:g}")
    return box


def _category_ids(categories: Any, src: str) -> set[Any] | None:
    if categories is None:
        return None
    if not isinstance(categories, list):
        raise DataError(src, "categories", f"expected a list, got {_kind(categories)}")
    ids = set()
    for i, cat in enumerate(categories):
        if not isinstance(cat, dict) or "id" not in cat:
            raise DataError(src, f"categories[{i}]", "expected an object with an 'id'")
        ids.add(cat["id"])
    return ids or None
