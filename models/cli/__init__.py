"""The model tools of the ``occupancy`` command: ``train``, ``synth``, ``eval``, ``export``.

Each module defines ``add_arguments(parser)`` and ``run(args) -> int`` and keeps heavy imports (torch,
numpy, cv2) inside ``run``. The one dispatcher is ``service.cli`` (the console script), which lists
these modules by name and imports only the one that runs; they raise ``models.errors.UsageError`` for
bad usage (exit 2). The commands that read cameras or videos (``detect``, ``label``, ``adapt``) stay in
``service.cli``: their frames come through the daemon's sources, which this library may not import.
"""
