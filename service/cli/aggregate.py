"""``occupancy aggregate``: totals per named group of cameras from the counts on a Zenoh mesh.

Publishes ``{prefix}/_total/{group}`` (and answers queries on it), serves ``GET /api/v1/totals``
and ``/api/v1/totals/{group}``; prints ``aggregating N group(s) ...`` once running; SIGTERM or
SIGINT stops it with exit 0.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, metavar="FILE", help="the groups file (YAML)")
    parser.add_argument(
        "--zenoh-connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="router endpoint, e.g. tcp/router:7447 (repeatable; replaces the file's list)",
    )
    parser.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="listen endpoint (peer/router)",
    )
    parser.add_argument("--http", metavar="HOST:PORT", help="HTTP endpoint address (port 0: a free one)")
    parser.add_argument("--no-http", action="store_true", help="do not serve HTTP")
    parser.add_argument(
        "--stale-after", type=float, metavar="S", help="seconds without a new count before a camera is stale"
    )


def run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from service.aggregate.config import load_aggregate_config
    from service.aggregate.http import HttpServer, create_app
    from service.aggregate.service import Aggregator
    from service.config.load import parse_host_port
    from service.errors import UsageError

    config = load_aggregate_config(args.config)
    if args.zenoh_connect:
        config.zenoh.connect = list(args.zenoh_connect)
    if args.zenoh_listen:
        config.zenoh.listen = list(args.zenoh_listen)
    if args.stale_after is not None:
        if not 0 < args.stale_after <= 86_400:
            raise UsageError(f"--stale-after {args.stale_after}: must be > 0 and at most 86400 seconds")
        config.stale_after_s = args.stale_after
    if args.http:
        config.http.host, config.http.port = parse_host_port(args.http)
    if args.no_http:
        config.http.enabled = False
    if config.zenoh.mode == "client" and not config.zenoh.connect and not config.zenoh.scouting:
        raise UsageError(
            f"{args.config}: zenoh.connect: a client needs a router endpoint (or --zenoh-connect)"
        )

    wake = threading.Event()
    previous = {s: signal.signal(s, lambda *_: wake.set()) for s in (signal.SIGTERM, signal.SIGINT)}
    aggregator = Aggregator(config).start()
    server = None
    try:
        if config.http.enabled:
            server = HttpServer(create_app(aggregator), config.http.host, config.http.port).start()
        where = f"; {server.url}/api/v1/totals" if server is not None else ""
        endpoints = ", ".join(config.zenoh.connect or config.zenoh.listen) or "scouting"
        print(
            f"aggregating {len(config.groups)} group(s) over zenoh {config.zenoh.mode} {endpoints}{where}",
            flush=True,
        )
        while not wake.wait(1.0):
            pass
    finally:
        if server is not None:
            server.stop()
        aggregator.close()
        for sig, old in previous.items():
            signal.signal(sig, old)
    return 0
