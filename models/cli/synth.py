"""``occupancy synth``: render synthetic overhead-fisheye scenes with CEPDOF-style annotations.

JPEG frames under ``DIR/images/`` and ``DIR/annotations.json``, or an H.264 MP4 (``--video``) with
its JSON beside it. Deterministic for a seed.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

LIGHTINGS = ("normal", "dim", "ir", "dark", "mixed")
STYLES = ("meeting", "office", "lounge", "cafeteria", "hall")
"""``models.synth.room.STYLES``, here so that ``--help`` does not load the renderer."""


def parse_people(text: str) -> tuple[int, int]:
    """``"3"`` -> (3, 3); ``"1-15"`` -> (1, 15)."""
    m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected N or MIN-MAX (for example 1-15), got {text!r}")
    lo = int(m.group(1))
    hi = int(m.group(2)) if m.group(2) is not None else lo
    if hi < lo:
        raise argparse.ArgumentTypeError(f"MIN must not exceed MAX in {text!r}")
    if hi > 200:
        raise argparse.ArgumentTypeError(f"at most 200 people per scene, got {text!r}")
    return lo, hi


def parse_rooms(text: str) -> tuple[str, ...]:
    """``"hall"`` -> ("hall",); ``"hall,cafeteria"`` -> ("hall", "cafeteria")."""
    rooms = tuple(dict.fromkeys(part.strip() for part in text.split(",") if part.strip()))
    unknown = [r for r in rooms if r not in STYLES]
    if not rooms or unknown:
        raise argparse.ArgumentTypeError(
            f"expected room styles among {', '.join(STYLES)} separated by commas, got {text!r}"
        )
    return rooms


_N = TypeVar("_N", int, float)


def _checked(
    parse: Callable[[str], _N], what: str, ok: Callable[[_N], bool], bound: str
) -> Callable[[str], _N]:
    """An argparse ``type``: ``parse(text)`` ("expected ``what``" when it fails), kept when ``ok``
    ("expected ``bound``" when not)."""

    def check(text: str) -> _N:
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"expected {bound}, got {text!r}")
        return value

    return check


_positive_int = _checked(int, "a whole number", lambda v: v >= 1, "a number of at least 1")
_positive_float = _checked(float, "a number", lambda v: 0 < v <= 1000, "a positive number up to 1000")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, help="output folder for images/ and annotations.json")
    parser.add_argument("--frames", type=_positive_int, default=100, help="number of frames (default 100)")
    parser.add_argument(
        "--size", type=_positive_int, default=608, help="square image side in pixels (default 608)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed; same seed, same output (default 0)")
    parser.add_argument(
        "--video",
        type=Path,
        help="write an H.264 MP4 clip (and FILE.json beside it) instead of JPEGs; implies --sequence",
    )
    parser.add_argument(
        "--fps",
        type=_positive_float,
        default=10.0,
        help="frames per second of sequences and videos (default 10)",
    )
    parser.add_argument(
        "--sequence",
        action="store_true",
        help="one clip in one room (people walk in, sit, leave) instead of independent scenes",
    )
    parser.add_argument(
        "--lighting", choices=LIGHTINGS, default="mixed", help="light and sensor conditions (default mixed)"
    )
    parser.add_argument(
        "--people",
        type=parse_people,
        default=(1, 15),
        metavar="MIN-MAX",
        help="people per scene (default 1-15)",
    )
    parser.add_argument(
        "--rooms",
        type=parse_rooms,
        default=(),
        metavar="STYLE[,STYLE]",
        help=f"room styles to render, equally often ({', '.join(STYLES)}; default all, weighted)",
    )
    parser.add_argument(
        "--no-distractors",
        action="store_true",
        help="no clothes on chairs, posters of people, floor reflections",
    )
    parser.add_argument("--jpeg-quality", type=int, default=None, metavar="Q",
                        help="sensor-side JPEG quality 1-100 (0 = none; default random per scene)")  # fmt: skip
    parser.add_argument(
        "--crf", type=int, default=26, help="H.264 quality for --video (0-51, lower is better; default 26)"
    )
    parser.add_argument("--workers", type=_positive_int, default=1,
                        help="processes rendering independent scenes (default 1; output is the same)")  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from models.errors import UsageError

    if args.out is None and args.video is None:
        raise UsageError("--out DIR is required (or --video FILE.mp4)")
    if not 64 <= args.size <= 4096:
        raise UsageError(f"--size must be 64..4096 pixels, got {args.size}")
    if args.jpeg_quality is not None and not 0 <= args.jpeg_quality <= 100:
        raise UsageError(f"--jpeg-quality must be 0..100, got {args.jpeg_quality}")
    if not 0 <= args.crf <= 51:
        raise UsageError(f"--crf must be 0..51, got {args.crf}")
    if args.video is not None:
        if args.video.suffix.lower() != ".mp4":
            raise UsageError(f"--video {args.video}: expected a file name ending in .mp4")
        if args.size % 2:
            raise UsageError(f"--size must be even for --video (H.264 4:2:0), got {args.size}")
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out}: exists and is not a folder")

    from models.synth.dataset import render_dataset

    try:
        path = render_dataset(
            args.out,
            frames=args.frames,
            size=args.size,
            seed=args.seed,
            lighting=args.lighting,
            people=args.people,
            rooms=args.rooms,
            distractors=not args.no_distractors,
            jpeg_quality=args.jpeg_quality,
            sequence=args.sequence or args.video is not None,
            fps=args.fps,
            video=args.video,
            crf=args.crf,
            progress=not args.quiet,
            workers=args.workers,
        )
    except ValueError as err:
        raise UsageError(str(err)) from err
    except OSError as err:
        raise UsageError(f"cannot write output: {err}") from err
    print(path)
    return 0
