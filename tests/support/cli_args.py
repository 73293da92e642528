"""``flags(gt=path, conf="0.05", per_image=True)`` -> ``["--gt", str(path), "--conf", "0.05", "--per-image"]``:
a command line's options written once per option, in the order given (``_`` in a name is ``-``;
``True`` is the bare flag)."""

from __future__ import annotations


def flags(**options: object) -> list[str]:
    argv: list[str] = []
    for name, value in options.items():
        argv.append("--" + name.replace("_", "-"))
        if value is not True:
            argv.append(str(value))
    return argv
