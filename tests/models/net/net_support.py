"""Shared helpers for the network, loss, detector and export tests: synthetic scenes, AP50, a tiny
model overfitted once per session to two synthetic images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from models.boxes import box_corners
from models.iou import rotated_iou

SCENE_SIZE = 256

# two scenes of three bright rotated rectangles each: [cx, cy, w, h, deg] in pixels of a 256 image
SCENE_BOXES = (
    np.array([[70, 80, 22, 44, 30], [180, 70, 30, 60, -50], [130, 185, 40, 84, 80]], dtype=np.float32),
    np.array([[60, 170, 18, 36, -20], [170, 160, 34, 72, 45], [110, 60, 26, 52, 0]], dtype=np.float32),
)


def draw_scene(boxes: np.ndarray, size: int = SCENE_SIZE) -> np.ndarray:
    """A dark ``[size, size, 3]`` uint8 BGR image with each box drawn as a bright filled rectangle
    with a darker stripe across its upper half (so that its 180-degree-symmetric pose is still clear)."""
    image = np.full((size, size, 3), 20, dtype=np.uint8)
    corners = box_corners(torch.from_numpy(boxes)).numpy()  # [N, 4, 2]
    for i, quad in enumerate(corners):
        colour = (200 + 20 * (i % 3), 220 - 30 * (i % 3), 230)
        cv2.fillPoly(image, [np.round(quad).astype(np.int32)], colour, lineType=cv2.LINE_AA)
    return image


def ap50(
    pred_boxes: np.ndarray, scores: np.ndarray, gt_boxes: np.ndarray, iou_threshold: float = 0.5
) -> float:
    """VOC-style AP at rotated IoU 0.5 (or ``iou_threshold``; all-point interpolation), one image set.

    ``pred_boxes`` ``[N, 5]``, ``scores`` ``[N]``, ``gt_boxes`` ``[M, 5]``.
    """
    if len(gt_boxes) == 0:
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    iou = rotated_iou(torch.from_numpy(pred_boxes[order]).float(), torch.from_numpy(gt_boxes).float()).numpy()
    taken = np.zeros(len(gt_boxes), dtype=bool)
    tp = np.zeros(len(order))
    for i in range(len(order)):
        candidates = np.where(~taken & (iou[i] >= iou_threshold))[0]
        if len(candidates):
            taken[candidates[np.argmax(iou[i, candidates])]] = True
            tp[i] = 1
    recall = np.cumsum(tp) / len(gt_boxes)
    precision = np.cumsum(tp) / np.arange(1, len(order) + 1)
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[1.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    return float(np.sum((r[1:] - r[:-1]) * p[1:]))


def rot90_boxes(boxes: np.ndarray, height: int) -> np.ndarray:
    """Boxes of an image of ``height`` rows after ``cv2.rotate(image, cv2.ROTATE_90_CLOCKWISE)``."""
    out = boxes.copy()
    out[:, 0] = height - 1 - boxes[:, 1]
    out[:, 1] = boxes[:, 0]
    out[:, 4] = boxes[:, 4] + 90.0
    return out


def training_scenes() -> list[tuple[np.ndarray, np.ndarray]]:
    """The two scenes and their 90-degree turns: ``(BGR image, boxes)`` pairs."""
    scenes = []
    for boxes in SCENE_BOXES:
        image = draw_scene(boxes)
        scenes.append((image, boxes))
        scenes.append((cv2.rotate(image, cv2.ROTATE_90_CLOCKWISE), rot90_boxes(boxes, SCENE_SIZE)))
    return scenes


def scenes_ap50(
    model: torch.nn.Module, scenes: list[tuple[np.ndarray, np.ndarray]], iou_threshold: float = 0.5
) -> float:
    """Worst AP50 (AP at ``iou_threshold``) over ``scenes`` of ``model`` run through a ``Detector``."""
    from models.detector import Detector

    detector = Detector.from_model(model, input_size=SCENE_SIZE, conf_threshold=0.3, nms_threshold=0.3)
    results = detector.detect_batch([image for image, _ in scenes])
    return min(
        ap50(r.boxes, r.scores, boxes, iou_threshold) for r, (_, boxes) in zip(results, scenes, strict=True)
    )


def overfit_tiny(max_steps: int = 600, seed: int = 0) -> tuple[torch.nn.Module, list[float]]:
    """Train ``sarm-tiny`` on ``training_scenes()`` until every scene has AP50 1.0 (checked every 25
    steps) or ``max_steps``; returns the model in eval mode and the loss history.

    Runs with one torch thread: on these tiny tensors extra threads only spin, and on a busy
    machine that spinning makes the run many times slower.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(seed)
        return _train_until_ap50(max_steps)
    finally:
        torch.set_num_threads(threads)


def _train_until_ap50(max_steps: int) -> tuple[torch.nn.Module, list[float]]:
    from models.loss import RotatedYoloLoss
    from models.net import build_model
    from models.preprocess import letterbox, to_tensor

    model = build_model("sarm-tiny")
    loss_fn = RotatedYoloLoss(model.anchors, model.strides)
    scenes = training_scenes()
    images, targets = [], []
    for image, boxes in scenes:
        rgb, box = letterbox(image, SCENE_SIZE)
        images.append(rgb)
        targets.append(torch.from_numpy(box.to_input(boxes)))
    x = to_tensor(images)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    history: list[float] = []
    for step in range(1, max_steps + 1):
        model.train()
        loss, _ = loss_fn(model(x), targets)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        history.append(float(loss.detach()))
        if step % 25 == 0 and step >= 100 and scenes_ap50(model.eval(), scenes) == 1.0:
            break
    return model.eval(), history


@pytest.fixture(scope="session")
def overfitted_tiny() -> tuple[torch.nn.Module, list[float]]:
    """``sarm-tiny`` overfitted once per test session to ``SCENE_BOXES``."""
    return overfit_tiny()
