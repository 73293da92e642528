"""``occupancy config check FILE``: validate a configuration file (exit 2 with the first error's place)."""

from __future__ import annotations

import argparse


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
    print(f"{args.file}: ok, {len(config.cameras)} camera(s)")
    for camera in config.cameras:
        state = "" if camera.enabled else " (disabled)"
        print(f"  {camera.id}: {source_kind(camera.source).value} {redact_url(camera.source)}{state}")
    return 0
