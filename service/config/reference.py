"""The configuration reference (``docs/CONFIG.md``), generated from the config models.

Every section of the file is a pydantic model in ``service.config.model`` whose fields carry a
``description``; this module walks them from ``DaemonConfig`` and writes, per section, a table of
key, type, default, bounds (``Field(ge=, le=, gt=, lt=, min_length=, ...)``) and description.
Nested sections (``cameras[].tracking``) and unions of sections (``cameras[].roi``: a circle or a
polygon) get sections of their own. Nothing here names a field: a new key or section in the models
appears in the reference when it is regenerated::

    python -m service.config.reference --write    # rewrite docs/CONFIG.md
    python -m service.config.reference --check    # exit 1 when docs/CONFIG.md is out of date
    python -m service.config.reference            # print it
"""

from __future__ import annotations

import argparse
import enum
import inspect
import re
import sys
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, SecretStr
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from service.config.model import DaemonConfig

REFERENCE_PATH = Path(__file__).resolve().parents[2] / "docs" / "CONFIG.md"
"""Where ``--write`` and ``--check`` put the reference in a checkout."""
TOP_LEVEL = "Top level"
COMMAND = "python -m service.config.reference --write"
"""The command that regenerates ``docs/CONFIG.md`` (named in the file and in the test's message)."""

HEADER = f"""# Configuration reference

<!-- Generated from the config models (service/config/model.py) by `{COMMAND}`; do not edit by hand. -->

The daemon reads one YAML file (`occupancy serve --config FILE`); every key below is optional unless
its default says **required**, and a key that is not listed is an error. `occupancy config check
FILE` validates a file and reports each problem as `FILE:LINE:COL: dotted.path: problem` (exit 2);
`occupancy config check FILE --print` prints the whole configuration with its defaults. A commented
example with every option: [deploy/config.example.yaml](../deploy/config.example.yaml). Flags of
`occupancy serve` override the file ([README](../README.md#commands)).

Types: `a | b` is one of the listed values; *optional* means the key may be left empty (`null`),
which the description explains; `[x, y]` is a pair of numbers. Bounds are inclusive (`>=`, `<=`) or
exclusive (`>`, `<`); some keys have further checks of their own, named in their description.
"""


@dataclass(frozen=True)
class Section:
    """One section of the reference: the model at a dotted path of the file (``cameras[].tracking``)."""

    path: str
    model: type[BaseModel]
    variant: str = ""
    """For a member of a union of sections: the value of its discriminator (``circle``)."""

    @property
    def title(self) -> str:
        return f"{self.path} ({self.variant})" if self.variant else self.path

    @property
    def anchor(self) -> str:
        return github_anchor(self.title)


def github_anchor(title: str) -> str:
    """The anchor GitHub gives a heading: lowercased, punctuation but ``-`` and ``_`` dropped,
    spaces turned to ``-`` (``"cameras[].roi (circle)"`` -> ``"camerasroi-circle"``)."""
    text = re.sub(r"[^\w\- ]", "", title.strip().lower())
    return text.replace(" ", "-")


def _unwrap(annotation: Any) -> tuple[Any, list[Any]]:
    """``Annotated[T, m1, m2]`` -> ``(T, [m1, m2])`` (nested ones flattened)."""
    metadata: list[Any] = []
    while typing.get_origin(annotation) is typing.Annotated:
        args = typing.get_args(annotation)
        annotation, metadata = args[0], [*metadata, *args[1:]]
    return annotation, metadata


def _union_members(annotation: Any) -> list[Any] | None:
    origin = typing.get_origin(annotation)
    if origin is typing.Union or origin is types.UnionType:
        return list(typing.get_args(annotation))
    return None


def _is_model(annotation: Any) -> bool:
    return inspect.isclass(annotation) and issubclass(annotation, BaseModel)


def _discriminator(annotation: Any, field: FieldInfo | None) -> str | None:
    """The discriminator key of a union of sections, from ``Field(discriminator=...)`` on the field
    or in the ``Annotated`` metadata of the union (``list[Zone]``, ``Roi | None``)."""
    if field is not None and isinstance(field.discriminator, str):
        return field.discriminator
    annotation, metadata = _unwrap(annotation)
    for item in metadata:
        if isinstance(item, FieldInfo) and isinstance(item.discriminator, str):
            return item.discriminator
    for arg in typing.get_args(annotation):
        found = _discriminator(arg, None)
        if found is not None:
            return found
    return None


def _variant_name(model: type[BaseModel], discriminator: str | None) -> str:
    if discriminator and discriminator in model.model_fields:
        value = model.model_fields[discriminator].default
        if value is not PydanticUndefined and value is not None:
            return f"{discriminator}: {value}"
    return model.__name__


def _models_in(annotation: Any) -> tuple[list[type[BaseModel]], bool]:
    """The section models a field holds, and whether it holds a list of them."""
    annotation, _ = _unwrap(annotation)
    members = _union_members(annotation)
    if members is not None:
        found: list[type[BaseModel]] = []
        listed = False
        for member in members:
            models, is_list = _models_in(member)
            found += [m for m in models if m not in found]
            listed = listed or is_list
        return found, listed
    origin = typing.get_origin(annotation)
    if origin in (list, tuple, set, frozenset, Sequence):
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        found = []
        for arg in args:
            models, _ = _models_in(arg)
            found += [m for m in models if m not in found]
        return found, bool(found)
    if _is_model(annotation):
        return [annotation], False
    return [], False


def sections(root: type[BaseModel] = DaemonConfig) -> list[Section]:
    """Every section below ``root`` in the order of the fields, depth first (``root`` itself first,
    with the path ``""``)."""
    out: list[Section] = [Section("", root)]

    def walk(path: str, model: type[BaseModel]) -> None:
        for name, field in model.model_fields.items():
            models, listed = _models_in(field.annotation)
            if not models:
                continue
            sub_path = f"{path}.{name}" if path else name
            sub_path += "[]" if listed else ""
            key = _discriminator(field.annotation, field) if len(models) > 1 else None
            for sub in models:
                variant = _variant_name(sub, key) if len(models) > 1 else ""
                out.append(Section(sub_path, sub, variant))
                walk(sub_path, sub)

    walk("", root)
    return out


def _type_text(annotation: Any, links: dict[type[BaseModel], Section]) -> str:
    """A type as a user writes it in YAML: ``int``, ``tcp | udp``, ``list of str``, a section link."""
    annotation, _ = _unwrap(annotation)
    members = _union_members(annotation)
    if members is not None:
        kept = [m for m in members if m is not type(None)]
        text = " or ".join(_type_text(m, links) for m in kept)
        return f"{text}, optional" if len(kept) < len(members) else text
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Literal:
        return " | ".join(_value_text(a) for a in args)
    if origin in (list, set, frozenset, Sequence):
        return f"list of {_type_text(args[0], links)}" if args else "list"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_text(args[0], links)}"
        return "[" + ", ".join(_type_text(a, links) for a in args) + "]"
    if origin is dict:
        return f"map of {_type_text(args[0], links)} to {_type_text(args[1], links)}" if args else "map"
    if _is_model(annotation):
        section = links.get(annotation)
        name = section.variant.split(": ")[-1] if section is not None and section.variant else "section"
        return f"[{name}](#{section.anchor})" if section is not None else annotation.__name__
    if annotation is SecretStr:
        return "secret str"
    if inspect.isclass(annotation):
        if issubclass(annotation, Path):
            return "path"
        if issubclass(annotation, enum.Enum):
            return " | ".join(_value_text(m.value) for m in annotation)
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def _value_text(value: Any) -> str:
    """A value as it would be written in YAML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "empty"
    if isinstance(value, SecretStr):
        return "**********"
    if isinstance(value, enum.Enum):
        return _value_text(value.value)
    if isinstance(value, Path):
        return str(value) if str(value).startswith(("/", ".")) else f"./{value}"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, str):
        return value if value else '""'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_value_text(v)}" for k, v in value.items()) + "}"
    return str(value)


def _default_text(field: FieldInfo, links: dict[type[BaseModel], Section]) -> str:
    if field.is_required():
        return "**required**"
    if field.default_factory is not None:
        if getattr(field, "default_factory_takes_data", False):
            return "from the other keys"  # pydantic calls it with the validated data
        value = field.default_factory()  # type: ignore[call-arg]
    else:
        value = field.default
    if isinstance(value, BaseModel):
        section = links.get(type(value))
        return f"[its defaults](#{section.anchor})" if section is not None else "its defaults"
    return "empty" if value is None else f"`{_value_text(value)}`"


_BOUNDS: tuple[tuple[str, str], ...] = (
    ("gt", ">"),
    ("ge", ">="),
    ("lt", "<"),
    ("le", "<="),
    ("multiple_of", "multiple of"),
    ("min_length", "length >="),
    ("max_length", "length <="),
)


def _bounds_text(field: FieldInfo) -> str:
    """``Field(gt=0, le=60)`` -> ``> 0, <= 60``; also lengths and a ``pattern``, and the bounds of
    an optional value (``int | None`` with ``ge=1``) or of ``Annotated`` metadata."""
    metadata = list(field.metadata)
    _, inner = _unwrap(field.annotation)
    metadata += inner
    parts: list[str] = []
    for item in metadata:
        for attr, sign in _BOUNDS:
            value = getattr(item, attr, None)
            if value is not None and not isinstance(item, FieldInfo):
                parts.append(f"{sign} {_value_text(value)}")
        pattern = getattr(item, "pattern", None)
        if isinstance(pattern, str):
            parts.append(f"pattern `{pattern}`")
    return ", ".join(dict.fromkeys(parts))


def _cell(text: str, *, literal: bool = False) -> str:
    """Text for one cell of a markdown table: one line, pipes escaped, ``rst`` literals as code;
    ``literal`` (a description): ``*`` outside code kept as it is (``'*.site.example'``, no emphasis)."""
    text = " ".join(text.split()).replace("``", "`")
    if literal:
        pieces = text.split("`")
        pieces[::2] = [piece.replace("*", "\\*") for piece in pieces[::2]]
        text = "`".join(pieces)
    return text.replace("|", "\\|")


def _docstring(model: type[BaseModel]) -> str:
    doc = inspect.getdoc(model) or ""
    if doc == inspect.getdoc(BaseModel):
        return ""
    return " ".join(doc.split()).replace("``", "`")


def table(section: Section, links: dict[type[BaseModel], Section]) -> str:
    """The markdown table of one section's keys."""
    rows = ["| key | type | default | bounds | description |", "|---|---|---|---|---|"]
    for name, field in section.model.model_fields.items():
        key = field.alias or name
        cells = (
            _cell(f"`{key}`"),
            _cell(_type_text(field.annotation, links)),
            _cell(_default_text(field, links)),
            _cell(_bounds_text(field)),
            _cell(field.description or "", literal=True),
        )
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def render(root: type[BaseModel] = DaemonConfig) -> str:
    """The whole reference as markdown."""
    found = sections(root)
    links: dict[type[BaseModel], Section] = {}
    for section in found[1:]:
        links.setdefault(section.model, section)
    parts = [HEADER]
    contents = ["## Sections", "", f"- [{TOP_LEVEL}](#{github_anchor(TOP_LEVEL)})"]
    contents += [f"- [{s.title}](#{s.anchor})" for s in found[1:]]
    parts.append("\n".join(contents) + "\n")
    for section in found:
        title = section.title or TOP_LEVEL
        doc = _docstring(section.model)
        block = [f"## {title}", ""]
        if doc:
            block += [doc, ""]
        block.append(table(section, links))
        parts.append("\n".join(block) + "\n")
    return "\n".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m service.config.reference",
        description="Print the configuration reference generated from the config models.",
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", action="store_true", help=f"write it to {REFERENCE_PATH.name} in docs/")
    group.add_argument("--check", action="store_true", help="exit 1 when docs/CONFIG.md is out of date")
    args = parser.parse_args(argv)
    text = render()
    if args.write:
        REFERENCE_PATH.write_text(text, encoding="utf-8")
        print(f"wrote {REFERENCE_PATH}", file=sys.stderr)
        return 0
    if args.check:
        current = REFERENCE_PATH.read_text(encoding="utf-8") if REFERENCE_PATH.exists() else ""
        if current != text:
            print(f"{REFERENCE_PATH} is out of date: run {COMMAND}", file=sys.stderr)
            return 1
        return 0
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
