"""``occupancy serve``: run the daemon until SIGTERM/SIGINT (exit 0 after a clean stop)."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from service.app import Daemon
    from service.config.model import DaemonConfig


def _repeatable(parser: argparse.ArgumentParser, flag: str, metavar: str, help: str) -> None:
    """An option that may be given more than once; its values in order (none given: ``[]``)."""
    parser.add_argument(flag, action="append", default=[], metavar=metavar, help=help)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config", metavar="FILE", help="YAML configuration file (see deploy/config.example.yaml)"
    )
    _repeatable(
        parser,
        "--source",
        "URL_OR_PATH",
        "a camera (rtsp://, http(s)://, file, image folder or glob, /dev/videoN); repeat for more; "
        "replaces the file's cameras, named cam0, cam1, ...",
    )
    parser.add_argument("--loop", action="store_true", help="play files and image sequences in a loop")
    parser.add_argument("--http", metavar="HOST:PORT", help="bind the HTTP API here (port 0: any free port)")
    _repeatable(parser, "--zenoh-listen", "ENDPOINT", "e.g. tls/0.0.0.0:7447; none given: loopback only")
    _repeatable(parser, "--zenoh-connect", "ENDPOINT", "e.g. tcp/router:7447")
    parser.add_argument(
        "--rtsp",
        metavar="HOST:PORT",
        help="also serve each camera at rtsp://HOST:PORT/{camera} (needs python3-gi and "
        "gir1.2-gst-rtsp-server-1.0; port 0: any free port)",
    )
    parser.add_argument(
        "--mqtt",
        metavar="HOST:PORT",
        help="also publish counts to the MQTT broker at HOST:PORT, with Home Assistant discovery "
        "(credentials, TLS and topics: mqtt: in the config; docs/MQTT.md)",
    )
    parser.add_argument("--data-dir", metavar="DIR", help="writable folder for the history database")
    parser.add_argument("--weights", metavar="FILE", help="detector weights (default: the bundled ones)")
    parser.add_argument(
        "--detector",
        choices=("auto", "sarm", "teacher"),
        help="auto (default): the teacher counts each camera until SARM has learnt it; sarm or teacher only",
    )


def build_config(args: argparse.Namespace) -> DaemonConfig:
    """The configuration from ``--config`` with every flag applied."""
    from service.config.load import apply_overrides, load_config
    from service.config.model import DaemonConfig

    config = load_config(args.config) if args.config else DaemonConfig()
    config = apply_overrides(
        config,
        sources=args.source,
        loop=args.loop,
        http=args.http,
        zenoh_listen=args.zenoh_listen,
        zenoh_connect=args.zenoh_connect,
        data_dir=args.data_dir,
        rtsp=getattr(args, "rtsp", None),
        mqtt=getattr(args, "mqtt", None),
    )
    from pydantic import ValidationError

    from service.errors import UsageError

    try:
        if getattr(args, "detector", None):
            config.model.detector = args.detector
        if getattr(args, "weights", None):
            config.model.weights = args.weights
    except ValidationError as err:
        raise UsageError(f"--detector/--weights: {err.errors()[0]['msg']}") from None
    return config


def announce(daemon: Daemon) -> None:
    """Print where the daemon serves (stdout, one line each; flushed for supervisors and tests)."""
    if daemon.http_port is not None:
        host = daemon.config.http.host
        shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        print(f"serving http://{shown}:{daemon.http_port}/", flush=True)
    if daemon.rtsp is not None:
        print(f"serving {daemon.rtsp.url('{camera}')}", flush=True)
    if daemon.mqtt is not None:
        print(
            f"publishing to {daemon.config.mqtt.broker_url} under {daemon.config.mqtt.base_topic}/",
            flush=True,
        )
    cams = ", ".join(f"{r.camera.id}={r.display_source}" for r in daemon.readers)
    print(f"cameras: {cams}", flush=True)


def run(args: argparse.Namespace) -> int:
    from models.errors import ModelsError
    from service.app import Daemon, exit_if_lingering, run_until_signal
    from service.errors import UsageError

    config = build_config(args)
    if not args.verbose:
        logging.getLogger().setLevel(config.log_level.upper())
    daemon = Daemon(config)
    try:
        code = run_until_signal(daemon, on_started=announce)
    except (UsageError, ModelsError) as err:
        # a detector pass still in native code would abort the interpreter's exit: say why, then go
        exit_if_lingering(daemon, 2, last_line=f"occupancy serve: error: {err}")
        raise
    code = exit_if_lingering(daemon, code)
    sys.stdout.flush()
    return code
