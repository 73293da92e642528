"""``occupancy config check FILE [--probe-live [--timeout S]]``: validate a configuration file (exit 2
with the first error's place)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from service.config.model import CameraConfig, DaemonConfig


DEFAULT_LIVE_TIMEOUT_S = 10.0
LIVE_NOT_PROBED = "live: not probed (--probe-live)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True, parser_class=type(parser))
    check = sub.add_parser("check", help="validate FILE and print a summary")
    check.add_argument("file", metavar="FILE")
    check.add_argument("--print", action="store_true", help="print the full configuration with defaults")
    check.add_argument(
        "--probe-live",
        action="store_true",
        help="also open each live source (rtsp://, rtsps://, http(s)://) and decode one frame",
    )
    check.add_argument(
        "--timeout",
        type=_positive_seconds,
        default=DEFAULT_LIVE_TIMEOUT_S,
        metavar="S",
        help=f"seconds to wait for a live source's first frame (default {DEFAULT_LIVE_TIMEOUT_S:g})",
    )


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not 0 < value <= 600:
        raise argparse.ArgumentTypeError(f"must be more than 0 and at most 600 seconds: {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    import json

    from service.config.load import load_config
    from service.sources import redact_url, source_kind

    config = load_config(args.file)
    if args.print:
        data = config.model_dump(mode="json")
        for camera in data["cameras"]:
            camera["source"] = redact_url(camera["source"])
        print(json.dumps(data, indent=2))
        return 0
    notes = probe_sources(config, args.file, live_timeout_s=args.timeout if args.probe_live else None)
    print(f"{args.file}: ok, {len(config.cameras)} camera(s)")
    for camera in config.cameras:
        state = "" if camera.enabled else " (disabled)"
        note = f" ({notes[camera.id]})" if camera.id in notes else ""
        print(f"  {camera.id}: {source_kind(camera.source).value} {redact_url(camera.source)}{state}{note}")
    return 0


def probe_sources(config: DaemonConfig, path: str, *, live_timeout_s: float | None = None) -> dict[str, str]:
    """Learn each enabled camera's frame size the way the daemon opens its source, and check that
    the camera's zones and lines lie inside that frame (:func:`check_inside_frame`).

    A file: PyAV opens it and decodes a frame. An image folder or glob: its first image, in the
    order the daemon plays them. A live stream (``rtsp://``, ``rtsps://``, ``http(s)://``): only with
    ``live_timeout_s`` (``--probe-live``): opened with the camera's own options, one frame decoded
    within that many seconds; otherwise noted as not probed.

    ``UsageError`` (exit 2) for the first problem: ``FILE:LINE:COL: cameras[i].source: SOURCE:
    problem`` (the source's credentials removed) for a source that does not play, or the zone or
    line point beyond the frame. A file or folder that does not exist here is only noted (it may
    exist where the daemon runs). Returns ``{camera id: note}`` for the summary.
    """
    from service.sources import SourceKind, source_kind
    from service.sources.probe import MediaProbe, probe_images, probe_live, probe_media

    notes: dict[str, str] = {}
    for index, camera in enumerate(config.cameras):
        if not camera.enabled:
            continue
        kind = source_kind(camera.source)
        probe: MediaProbe
        if kind is SourceKind.FILE or kind is SourceKind.IMAGES:
            try:
                probe = probe_media(camera.source) if kind is SourceKind.FILE else probe_images(camera.source)
            except FileNotFoundError:
                notes[camera.id] = "not found here: not probed"
                continue
            ok = "video ok" if kind is SourceKind.FILE else f"first image {probe.width}x{probe.height} ok"
        elif kind is SourceKind.RTSP or kind is SourceKind.HTTP:
            if live_timeout_s is None:
                notes[camera.id] = LIVE_NOT_PROBED
                continue
            probe = probe_live(camera, kind, live_timeout_s)
            ok = f"live: {probe.width}x{probe.height} frame ok"
        else:
            continue
        if probe.problem is not None:
            raise _source_error(path, index, camera.source, probe.problem)
        check_inside_frame(path, index, camera, probe.width, probe.height)
        notes[camera.id] = ok
    return notes


def check_inside_frame(path: str, index: int, camera: CameraConfig, width: int, height: int) -> None:
    """``UsageError`` at the ``FILE:LINE:COL`` of the first zone point, circle centre or line end of
    ``cameras[index]`` outside ``width`` x ``height`` (``cameras[0].zones[0].points[2]: zone 'desk':
    point [700, 10] is outside the 640x480 frame``); nothing when all lie inside."""
    from service.config.bounds import outside_frame
    from service.config.load import dotted_path
    from service.errors import UsageError

    outside = outside_frame(camera, width, height)
    if outside is not None:
        loc = ("cameras", index, *outside.loc)
        raise UsageError(f"{_where(path, loc)}: {dotted_path(loc)}: {outside.reason}")


def _source_error(path: str, index: int, source: str, problem: str) -> Exception:
    from service.errors import UsageError
    from service.sources import redact_url

    where = _where(path, ("cameras", index, "source"))
    return UsageError(f"{where}: cameras[{index}].source: {redact_url(source)}: {problem}")


def _where(path: str, loc: tuple[str | int, ...]) -> str:
    """``FILE:LINE:COL`` of the node at ``loc`` in the configuration file (``FILE`` when not found)."""
    import yaml

    from service.config.load import find_node, node_location, read_config_text

    try:
        root = yaml.compose(read_config_text(path), Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return path
    return node_location(path, find_node(root, loc) if root is not None else None)
