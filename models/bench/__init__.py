"""Speed figures for the library: ``occupancy bench geometry|detector|synth|train|tracker``.

Each module defines ``add_arguments(parser)`` and ``run(args) -> int``; the one registry of targets
(these and the daemon's ``service.bench``) is ``service.cli.bench.TARGETS``.
"""
