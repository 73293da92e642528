"""``occupancy config check FILE``: validate a configuration file (exit 2 with the first error's place)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from service.config.model import DaemonConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True, parser_class=type(parser))
    check = sub.add_parser("check", help="validate FILE and print a summary")
    check.add_argument("file", metavar="FILE")
    check.add_argument("--print", action="store_true", help="print the full configuration with defaults")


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
    notes = probe_file_sources(config, args.file)
    print(f"{args.file}: ok, {len(config.cameras)} camera(s)")
    for camera in config.cameras:
        state = "" if camera.enabled else " (disabled)"
        note = f" ({notes[camera.id]})" if camera.id in notes else ""
        print(f"  {camera.id}: {source_kind(camera.source).value} {redact_url(camera.source)}{state}{note}")
    return 0


def probe_file_sources(config: DaemonConfig, path: str) -> dict[str, str]:
    """Open every enabled file camera's source with PyAV, decode a frame, and check that the
    camera's zones and lines lie inside that frame.

    ``UsageError`` (exit 2) for the first problem: ``FILE:LINE:COL: cameras[i].source: SOURCE:
    problem`` for a file that is not a playable video, ``FILE:LINE:COL: cameras[i].zones[j].points[k]:
    zone 'desk': point [700, 10] is outside the 640x480 frame`` (or ``lines[j].points[k]``, a circle's
    ``cx``/``cy``) for a zone or line beyond the frame. A file that does not exist here is only noted
    (it may exist where the daemon runs). Returns ``{camera id: note}`` for the summary.
    """
    from service.config.bounds import outside_frame
    from service.config.load import dotted_path
    from service.errors import UsageError
    from service.sources import SourceKind, redact_url, source_kind
    from service.sources.probe import probe_media

    notes: dict[str, str] = {}
    for index, camera in enumerate(config.cameras):
        if not camera.enabled or source_kind(camera.source) is not SourceKind.FILE:
            continue
        try:
            probe = probe_media(camera.source)
        except FileNotFoundError:
            notes[camera.id] = "not found here: not probed"
            continue
        if probe.problem is not None:
            where = _where(path, ("cameras", index, "source"))
            raise UsageError(
                f"{where}: cameras[{index}].source: {redact_url(camera.source)}: {probe.problem}"
            )
        outside = outside_frame(camera, probe.width, probe.height)
        if outside is not None:
            loc = ("cameras", index, *outside.loc)
            raise UsageError(f"{_where(path, loc)}: {dotted_path(loc)}: {outside.reason}")
        notes[camera.id] = "video ok"
    return notes


def _where(path: str, loc: tuple[str | int, ...]) -> str:
    """``FILE:LINE:COL`` of the node at ``loc`` in the configuration file (``FILE`` when not found)."""
    import yaml

    from service.config.load import find_node, node_location, read_config_text

    try:
        root = yaml.compose(read_config_text(path), Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return path
    return node_location(path, find_node(root, loc) if root is not None else None)
