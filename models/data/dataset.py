"""Training data: frames of CEPDOF/HABBOF/MW-R or rendered datasets, letterboxed and augmented.

``TrainingSet[i]`` gives one network input and its boxes:

* ``image``: ``[3, S, S]`` float32 RGB in ``[0, 1]`` (letterboxed with ``models.preprocess.letterbox``,
  the same function inference uses, then augmented at the input size);
* ``boxes``: ``[n, 5]`` float32 ``[cx, cy, w, h, degrees clockwise]`` in input pixels.

``collate`` stacks a batch into ``images [B, 3, S, S]`` and ``targets: list[Tensor[n_i, 5]]``.

Augmentation is deterministic: sample ``i`` of epoch ``e`` draws its randomness from
``numpy.random.default_rng([seed, e, i])``, so a resumed run sees exactly the frames an uninterrupted
run would have seen. Letterboxed frames are cached in memory (decoded once) up to ``cache_mb``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader

from models.data.augment import AugmentConfig, augment
from models.data.formats import Dataset, ImageId, load_dataset
from models.errors import DataError

Batch = tuple[Tensor, list[Tensor]]
"""``images [B, 3, S, S]`` float32 RGB in ``[0, 1]`` and ``B`` boxes tensors ``[n_i, 5]`` (input px)."""


@dataclass(frozen=True)
class Frame:
    """One annotated frame of a source dataset: its file, id and ``[N, 5]`` boxes (original pixels)."""

    path: Path
    image_id: ImageId
    boxes: np.ndarray
    ignored: np.ndarray | None = None
    """``[M, 5]`` crowd and ignored annotations (original pixels): neither positives nor negatives."""


def read_frames(source: str | os.PathLike[str]) -> tuple[Dataset, list[Frame]]:
    """Read a dataset (COCO-style JSON, a folder holding ``annotations.json``, or a HABBOF folder).

    Crowd and ignored annotations are left out of the training boxes. Raises ``DataError`` when the
    source or its images cannot be found.
    """
    path = Path(source)
    if not path.exists():
        raise DataError(str(path), "", "no such file or folder")
    if path.is_dir() and (path / "annotations.json").is_file():
        path = path / "annotations.json"
    dataset = load_dataset(path)
    if len(dataset) == 0:
        raise DataError(str(path), "images", "the dataset has no images")
    image_dir = dataset.resolve_image_dir()
    frames = []
    for record in dataset.images:
        anns = dataset.annotations_by_image[record.id]
        frames.append(
            Frame(
                image_dir / record.file_name,
                record.id,
                _stack([a.bbox for a in anns if not (a.iscrowd or a.ignore)]),
                _stack([a.bbox for a in anns if a.iscrowd or a.ignore]),
            )
        )
    return dataset, frames


def read_image(path: Path) -> np.ndarray:
    """``[H, W, 3]`` uint8 BGR; ``DataError`` if the file is missing or not an image."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DataError(str(path), "", "cannot read the image (missing or not an image file)")
    return image


def to_tensor(image_rgb: np.ndarray) -> Tensor:
    """``[H, W, 3]`` uint8 RGB -> ``[3, H, W]`` float32 RGB in ``[0, 1]``."""
    return torch.from_numpy(np.ascontiguousarray(image_rgb.transpose(2, 0, 1))).float().div_(255.0)


def _stack(boxes: list[np.ndarray]) -> np.ndarray:
    return np.stack(boxes).astype(np.float32) if boxes else np.zeros((0, 5), np.float32)


def with_ignored(boxes: np.ndarray, ignored: np.ndarray | None) -> np.ndarray:
    """``[N, 5]`` people and ``[M, 5]`` ignore-only boxes -> ``[N + M, 6]`` with a flag column (1 =
    ignore only); just ``boxes`` when there is nothing to ignore."""
    if ignored is None or not len(ignored):
        return boxes
    flags = np.r_[np.zeros(len(boxes)), np.ones(len(ignored))].astype(np.float32)[:, None]
    return np.concatenate([np.concatenate([boxes, ignored]).astype(np.float32), flags], axis=1)


def letterbox_frame(image_bgr: np.ndarray, boxes: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Letterbox a BGR frame to an RGB ``size x size`` input as inference does; boxes ``[N, 5]``
    follow (input px)."""
    from models.preprocess import letterbox

    image, lb = letterbox(image_bgr, size)
    cols = boxes.shape[1] if boxes.ndim == 2 else 5
    rows = np.asarray(boxes, dtype=np.float32).reshape(-1, cols).copy()
    rows[:, :5] = lb.to_input(torch.as_tensor(rows[:, :5])).numpy()
    return np.ascontiguousarray(image), rows


class TrainingSet(torch.utils.data.Dataset[tuple[Tensor, Tensor]]):
    """The frames of one or more datasets as augmented network inputs (see the module docstring).

    Args:
        sources: dataset files or folders (``read_frames``).
        input_size: ``S``, the square network input in pixels.
        augment: the random augmentation, or None for plain letterboxed frames.
        seed: base of the per-sample random streams.
        cache_mb: memory for letterboxed frames (uint8 ``S x S x 3`` each); 0 disables the cache.
    """

    def __init__(
        self,
        sources: Sequence[str | os.PathLike[str]],
        input_size: int,
        *,
        augment: AugmentConfig | None = None,
        seed: int = 0,
        cache_mb: int = 2048,
    ) -> None:
        if not sources:
            raise DataError("training data", "", "no dataset given")
        self.frames: list[Frame] = []
        for source in sources:
            self.frames.extend(read_frames(source)[1])
        self.input_size = int(input_size)
        self.augment = augment
        self.seed = int(seed)
        self.epoch = 0
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._cache_slots = (cache_mb * 1024 * 1024) // (self.input_size * self.input_size * 3)

    def set_epoch(self, epoch: int) -> None:
        """Select the random streams of ``epoch`` (call before iterating)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.frames)

    def letterboxed(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``index`` letterboxed: ``[S, S, 3]`` uint8 RGB and ``[N, 5]`` boxes in input pixels
        (``[N, 6]`` with an ignore flag when the frame has ignore-only boxes, ``with_ignored``)."""
        cached = self._cache.get(index)
        if cached is not None:
            return cached
        frame = self.frames[index]
        item = letterbox_frame(
            read_image(frame.path), with_ignored(frame.boxes, frame.ignored), self.input_size
        )
        if len(self._cache) < self._cache_slots:
            self._cache[index] = item
        return item

    def __getitem__(self, index: int) -> tuple[Tensor, Tensor]:
        image, boxes = self.letterboxed(index)
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, self.epoch, index])
            image, boxes = augment(image, boxes, self.augment, rng)
        return to_tensor(image), torch.from_numpy(np.ascontiguousarray(boxes, dtype=np.float32))


def collate(batch: Sequence[tuple[Tensor, Tensor]]) -> Batch:
    """``[(image [3, S, S], boxes [n_i, 5]), ...]`` -> ``(images [B, 3, S, S], [boxes_i, ...])``."""
    images = torch.stack([image for image, _ in batch])
    return images, [boxes for _, boxes in batch]


def make_loader(
    dataset: TrainingSet, batch_size: int, *, shuffle: bool, seed: int, epoch: int, workers: int = 0
) -> DataLoader[tuple[Tensor, Tensor]]:
    """A loader over ``dataset`` for ``epoch``: the order is a fixed function of ``(seed, epoch)``."""
    dataset.set_epoch(epoch)
    generator = torch.Generator().manual_seed(seed * 100_003 + epoch)
    return DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=shuffle,
        generator=generator,
        num_workers=workers,
        collate_fn=collate,
        drop_last=shuffle and len(dataset) > batch_size,
        persistent_workers=False,
    )
