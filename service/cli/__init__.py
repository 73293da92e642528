"""The ``occupancy`` console script: one sub-command per module, loaded only when it runs.

The one dispatcher for every command: the daemon's (``service.cli.*``) and the model tools beside the
library they drive (``models.cli.*``: train, synth, eval, export); ``bench`` runs a checkout's benches.

Exit codes: 0 ok; 2 bad usage or bad input, with one line on stderr saying what and where; 1 any
other failure. Each command module defines ``add_arguments(parser)`` and ``run(args) -> int`` and
keeps heavy imports (torch, av, fastapi) inside ``run``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

# command -> (module, one-line help); explicit and ordered. Modules are named, not imported, so
# ``--help`` imports none of them (and models never imports service: the arrow points this way).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("service.cli.demo", "run the daemon on the bundled sample clip with the bundled weights"),
    "serve": ("service.cli.serve", "run the daemon"),
    "config": ("service.cli.config", "check a configuration file"),
    "detect": ("service.cli.detect", "detect people in images or videos"),
    "label": ("service.cli.label", "pseudo-label frames with the fisheye teacher (a CEPDOF dataset)"),
    "eval": ("models.cli.eval", "evaluate detections with the CEPDOF protocol"),
    "train": ("models.cli.train", "train a detector"),
    "adapt": ("service.cli.adapt", "fine-tune the SARM weights to one camera with the teacher's labels"),
    "export": ("models.cli.export", "export a detector to ONNX or TorchScript"),
    "synth": ("models.cli.synth", "render synthetic overhead-fisheye scenes"),
    "bench": ("service.cli.bench", "print speed figures"),
    "watch": ("clients.watch", "live counts in the terminal"),
    "aggregate": ("service.cli.aggregate", "totals per group of cameras over Zenoh"),
}


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    """The parser, with only the sub-command named in ``argv`` imported and filled in.

    ``--help`` lists every command from ``COMMANDS`` without importing any of them.
    """
    parser = OneLineParser(
        prog="occupancy",
        description="Count people under ceiling fisheye cameras and stream what they see.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, (module_name, help_text) in COMMANDS.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            module = importlib.import_module(module_name)
            module.add_arguments(command)
            command.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from models.errors import ModelsError
    from service.errors import UsageError

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose + 1, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    run: Callable[[argparse.Namespace], int | None] = args._run
    try:
        return int(run(args) or 0)
    except (UsageError, ModelsError) as err:
        print(f"occupancy {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
