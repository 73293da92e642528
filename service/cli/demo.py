"""``occupancy demo``: the daemon on the bundled sample clip (looped) with the bundled weights, counting
with SARM alone (the clip is rendered, SARM's own domain; no teacher, no learning)."""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

DEMO_CLIP = Path(__file__).resolve().parents[2] / "models" / "assets" / "demo.mp4"
DEMO_CAMERA = "demo"
"""The demo's one camera: its live view is ``/view/demo``."""
DEMO_CAMERA_NAME = "Demo room"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--http", metavar="HOST:PORT", default="127.0.0.1:8080", help="default 127.0.0.1:8080"
    )
    parser.add_argument("--data-dir", metavar="DIR", help="history folder (default: a new temporary folder)")
    parser.add_argument("--no-zenoh", action="store_true", help="do not publish over Zenoh")
    parser.add_argument("--clip", metavar="FILE", help="another clip instead of the bundled sample")
    parser.add_argument("--weights", metavar="FILE", help="other weights instead of the bundled ones")


def run(args: argparse.Namespace) -> int:
    from service.app import Daemon, exit_if_lingering, run_until_signal
    from service.cli.serve import announce
    from service.config.load import apply_overrides
    from service.config.model import CameraConfig, DaemonConfig
    from service.errors import UsageError

    clip = Path(args.clip) if args.clip else DEMO_CLIP
    if not clip.is_file():
        raise UsageError(f"the demo clip is not installed: {clip}")
    data_dir = args.data_dir or tempfile.mkdtemp(prefix="occupancy-demo-")
    config = DaemonConfig(
        cameras=[CameraConfig(id=DEMO_CAMERA, name=DEMO_CAMERA_NAME, source=str(clip), loop=True)]
    )
    config = apply_overrides(config, http=args.http, data_dir=data_dir)
    # the bundled clip is a render, SARM's own domain: it counts with SARM from the start (a real
    # camera starts with the teacher and learns, model.detector auto)
    config.model.detector = "sarm"
    if args.weights:
        config.model.weights = Path(args.weights)
    config.zenoh.enabled = not args.no_zenoh
    if not args.verbose:
        logging.getLogger().setLevel(logging.INFO)

    def started(daemon: Daemon) -> None:
        announce(daemon)
        if daemon.http_port is not None:
            base = f"http://{config.http.host}:{daemon.http_port}/"
            print(f"dashboard: {base}  (Ctrl-C stops)", flush=True)
            print(f"live view: {base}view/{DEMO_CAMERA}", flush=True)
            print(f"API docs:  {base}docs", flush=True)

    daemon = Daemon(config)
    return exit_if_lingering(daemon, run_until_signal(daemon, on_started=started))
