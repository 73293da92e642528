"""``occupancy bench lifecycle --source FOLDER``: the ``model.detector: auto`` lifecycle, timed.

Runs the real daemon with the default configuration (``model.detector: auto``, the shipped weights,
the default ``model.auto`` and ``adaptation`` settings unless given: ``--adapt-minutes``, ``--adapt
KEY=VALUE``) on ``--cameras`` cameras (1), each
playing ``--source`` (an image folder looped at ``--fps``, in name order), for ``--minutes``. Once a
second it samples each camera's ``counting`` status and latest count; when the frame that count belongs to is one of
the hand-labelled frames (``--labels`` CEPDOF files whose image file names match the folder's), the
count is compared with the truth. ``--darken`` plays darkened copies of the frames instead
(``models.teacher.measure.darken``; written to a temporary folder, never into the project).

Prints (``--json``: one object): seconds to the first count, to the first count of a labelled frame
(when the passes fall on one depends on how they line up with the loop), to the first count within 1
of the truth, to ``proven``; per detector (teacher, SARM), the labelled counts seen, their mean absolute
error and the share within 1; the agreement figures (with several cameras: those per camera, and
when the last became proven); and ``--plot PNG`` draws the phases over time with the counts against
the truth and each round's agreement against the bar, a row per camera (the README's lifecycle
figure). The run stops ``--stop-proven-s`` after every camera is proven. The samples are written to
``{data-dir}/lifecycle-samples.json``; ``--from-samples FILE`` prints and draws a past run again
without running anything.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bench.options import add_json

SAMPLE_S = 1.0
SAMPLES_FILE = "lifecycle-samples.json"


@dataclass
class Sample:
    """One look at the camera: ``t`` seconds since the start."""

    t: float
    camera: str
    phase: str
    detector: str
    ap50: float | None
    count: int | None
    truth: int | None
    adaptation: str


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", type=Path, help="the camera: an image folder (looped)")
    parser.add_argument("--cameras", type=int, default=1, help="cameras playing the folder at once (1)")
    parser.add_argument("--labels", type=Path, nargs="*", default=[], help="CEPDOF files of labelled frames")
    parser.add_argument("--data-dir", type=Path, help="the daemon's data folder (kept)")
    parser.add_argument("--minutes", type=float, default=20.0, help="how long to run (20)")
    parser.add_argument("--fps", type=float, default=5.0, help="frames taken from the source per second (5)")
    parser.add_argument("--adapt-minutes", type=float, help="adaptation.minutes (default: the config's)")
    parser.add_argument(
        "--adapt", action="append", default=[], metavar="KEY=VALUE",
        help="another cameras[].adaptation setting (repeatable; for example burst_all=true)",
    )  # fmt: skip
    parser.add_argument("--darken", action="store_true", help="play darkened copies of the frames")
    parser.add_argument("--stop-proven-s", type=float, default=120.0,
                        help="stop this long after every camera is proven (120; 0: run all --minutes)")  # fmt: skip
    parser.add_argument("--plot", type=Path, help="write the lifecycle figure (PNG)")
    parser.add_argument("--title", help="the figure's title (the folder's name)")
    parser.add_argument(
        "--from-samples", type=Path, help="a past run's samples file: print and draw it again"
    )
    add_json(parser)


def _truth(labels: list[Path]) -> dict[str, int]:
    """``{image file stem: people}`` of the labelled frames (ignored boxes left out)."""
    from models.data.formats import load_dataset

    truth: dict[str, int] = {}
    for path in labels:
        data = load_dataset(path)
        for image in data.images:
            people = [
                a for a in data.annotations_by_image.get(image.id, []) if not a.ignore and not a.iscrowd
            ]
            truth[Path(image.file_name).stem] = len(people)
    return truth


def _darkened(source: Path, folder: Path) -> Path:
    import cv2

    from models.teacher.measure import darken
    from service.sources.kinds import list_images

    for i, path in enumerate(list_images(str(source))):
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is not None:
            cv2.imwrite(str(folder / f"{path.stem}.png"), darken(image, seed=i))
    return folder


def run(args: argparse.Namespace) -> int:
    from service.app import Daemon
    from service.config.model import CameraConfig, DaemonConfig
    from service.errors import UsageError
    from service.sources.kinds import list_images

    if args.from_samples is not None:
        return _report(load_samples(args.from_samples), args)
    if args.source is None or args.data_dir is None:
        raise UsageError("bench lifecycle: --source and --data-dir are needed (or --from-samples FILE)")
    if args.cameras < 1 or args.minutes <= 0 or args.fps <= 0:
        raise UsageError("bench lifecycle: --cameras >= 1, --minutes and --fps > 0")
    work = Path(tempfile.mkdtemp(prefix="occupancy-lifecycle-"))
    try:
        source = _darkened(args.source, work) if args.darken else args.source
        stems = [p.stem for p in list_images(str(source))]
        truth = _truth(args.labels)
        adaptation = dict(item.partition("=")[::2] for item in args.adapt)
        if args.adapt_minutes is not None:
            adaptation["minutes"] = str(args.adapt_minutes)
        try:
            cameras = [
                CameraConfig(id=f"cam{i}", source=str(source), loop=True, fps=args.fps, adaptation=adaptation)
                for i in range(args.cameras)
            ]
        except ValueError as err:  # pydantic's ValidationError is one
            raise UsageError(f"--adapt: {str(err).splitlines()[0]}: {adaptation}") from None
        config = DaemonConfig(cameras=cameras, data_dir=args.data_dir)
        config.zenoh.enabled = False
        config.http.enabled = False
        samples = _run(Daemon(config), stems, truth, args)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    (args.data_dir / SAMPLES_FILE).write_text(json.dumps([asdict(s) for s in samples]))
    args.title = args.title or f"{args.source.name}{' (darkened)' if args.darken else ''}"
    return _report(samples, args)


def load_samples(path: Path) -> list[Sample]:
    """The samples a run wrote (``{data-dir}/lifecycle-samples.json``)."""
    from service.errors import UsageError

    try:
        return [Sample(**row) for row in json.loads(path.read_text())]
    except (OSError, ValueError, TypeError) as err:
        raise UsageError(f"--from-samples {path}: not a lifecycle samples file ({err})") from None


def _report(samples: list[Sample], args: argparse.Namespace) -> int:
    ids = sorted({s.camera for s in samples})
    result = summary(samples) if len(ids) <= 1 else many_summary(samples, ids)
    if args.plot:
        plot(samples, args.plot, title=args.title or "camera")
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0


def _sample(cam: Any, t: float, stems: list[str], truth: dict[str, int]) -> Sample:
    counting, snap, adapting = cam.counting.latest, cam.counts.latest, cam.adaptation
    stem = stems[snap.frame % len(stems)] if snap is not None else None
    return Sample(
        t,
        cam.info.id,
        str(counting.phase) if counting else "",
        counting.detector if counting else "",
        counting.agreement.ap50 if counting else None,
        snap.count if snap is not None else None,
        truth.get(stem) if stem is not None else None,
        str(adapting.state) if adapting else "",
    )


def _run(daemon: Any, stems: list[str], truth: dict[str, int], args: argparse.Namespace) -> list[Sample]:
    samples: list[Sample] = []
    start = time.monotonic()
    all_proven_at: float | None = None
    with daemon:
        cams = [daemon.hub.get(f"cam{i}") for i in range(args.cameras)]
        while time.monotonic() - start < args.minutes * 60:
            time.sleep(SAMPLE_S)
            t = time.monotonic() - start
            now = [_sample(cam, t, stems, truth) for cam in cams]
            samples.extend(now)
            if all_proven_at is None and all(s.phase == "proven" for s in now):
                all_proven_at = t
            if all_proven_at is not None and args.stop_proven_s and t - all_proven_at >= args.stop_proven_s:
                break
    return samples


def summary(samples: list[Sample]) -> dict[str, Any]:
    """The figures of a run (see the module docstring)."""

    def first(cond: Any) -> float | None:
        return next((round(s.t, 1) for s in samples if cond(s)), None)

    labelled = [s for s in samples if s.truth is not None and s.count is not None]
    per_detector: dict[str, Any] = {}
    for detector in ("teacher", "sarm"):
        seen = [s for s in labelled if s.detector == detector]
        errors = [abs(int(s.count) - int(s.truth)) for s in seen]  # type: ignore[arg-type]
        per_detector[detector] = {
            "labelled_counts": len(seen),
            "count_mae": round(sum(errors) / len(errors), 3) if errors else None,
            "within_1": round(sum(e <= 1 for e in errors) / len(errors), 3) if errors else None,
        }
    last = samples[-1] if samples else None
    return {
        "first_count_s": first(lambda s: s.count is not None),
        "first_labelled_count_s": first(lambda s: s.truth is not None and s.count is not None),
        "first_within_1_s": first(
            lambda s: s.truth is not None and s.count is not None and abs(s.count - s.truth) <= 1
        ),
        "proven_s": first(lambda s: s.phase == "proven"),
        "ran_s": round(last.t, 1) if last else 0.0,
        "final_phase": last.phase if last else None,
        "final_agreement_ap50": last.ap50 if last else None,
        "by_detector": per_detector,
    }


def many_summary(samples: list[Sample], cameras: list[str]) -> dict[str, Any]:
    """Each camera's :func:`summary`, and when the last of them became proven (None: not all did)."""
    each = {cam: summary([s for s in samples if s.camera == cam]) for cam in cameras}
    proven = [r["proven_s"] for r in each.values()]
    return {"all_proven_s": max(proven) if None not in proven else None, "cameras": each}


def plot(samples: list[Sample], path: Path, *, title: str, bar: float | None = None) -> Path:
    """The lifecycle figure, a row per camera: phase bands over time, the published counts and the
    truth, and on the right axis each round's agreement with the teacher against ``bar`` (default:
    ``model.auto.min_agreement``)."""
    import matplotlib

    from service.config.model import AutoConfig

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cameras = sorted({s.camera for s in samples})
    fig, axes = plt.subplots(
        len(cameras), 1, figsize=(9, 1.2 + 2.4 * len(cameras)), dpi=110, sharex=True, squeeze=False
    )
    for ax, cam in zip(axes[:, 0], cameras, strict=True):
        _plot_camera(
            ax,
            [s for s in samples if s.camera == cam],
            cam if len(cameras) > 1 else "",
            AutoConfig().min_agreement if bar is None else bar,
        )
    axes[0, 0].set_title(f"{title}: learning (amber), proven (green), drifted (red)")
    axes[-1, 0].set_xlabel("minutes since start")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _plot_camera(ax: Any, samples: list[Sample], label: str, bar: float) -> None:
    colours = {"learning": "#fde9c7", "proven": "#d5f0d5", "drifted": "#f6d0d0"}
    minutes = [s.t / 60 for s in samples]
    for i, s in enumerate(samples[:-1]):
        ax.axvspan(minutes[i], minutes[i + 1], color=colours.get(s.phase, "#eeeeee"), lw=0)
    counted = [(m, s.count, s.detector) for m, s in zip(minutes, samples, strict=True) if s.count is not None]
    for detector, marker, colour in (("teacher", "o", "#b06000"), ("sarm", ".", "#1f5fa8")):
        pts = [(m, c) for m, c, d in counted if d == detector]
        if pts:
            ax.plot(*zip(*pts, strict=True), marker, ms=3, color=colour, label=f"count ({detector})")
    truth = [(m, s.truth) for m, s in zip(minutes, samples, strict=True) if s.truth is not None]
    if truth:
        ax.plot(*zip(*truth, strict=True), "k_", ms=10, mew=2, label="truth (labelled frames)")
    ax.set_ylabel(f"{label} people".strip())
    handles, labels = ax.get_legend_handles_labels()
    agreement = [(m, s.ap50) for m, s in zip(minutes, samples, strict=True) if s.ap50 is not None]
    if agreement:
        right = ax.twinx()
        right.step(*zip(*agreement, strict=True), where="post", color="#6a3d9a", lw=1.5)
        right.axhline(bar, color="#6a3d9a", ls="--", lw=1)
        right.set_ylim(0, 1)
        right.set_ylabel("agreement AP50", color="#6a3d9a")
        handles += [right.lines[0], right.lines[1]]
        labels += ["agreement with the teacher", f"bar ({bar:g})"]
    ax.legend(handles, labels, loc="lower left", fontsize=7, ncol=2)
