"""docs/CONFIG.md is the generator's output from the config models, and the generator follows the models."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import pytest
from pydantic import BaseModel, ConfigDict, Field

from service.config import reference
from service.config.model import DaemonConfig

REPO = Path(__file__).resolve().parents[3]


def test_docs_config_md_is_current() -> None:
    written = (REPO / "docs" / "CONFIG.md").read_text(encoding="utf-8")
    assert written == reference.render(), (
        f"docs/CONFIG.md is out of date with service/config/model.py: run `{reference.COMMAND}`"
    )


def test_every_field_of_every_section_has_a_row_and_a_description() -> None:
    text = reference.render()
    found = reference.sections(DaemonConfig)
    nested = {type(value) for _, value in DaemonConfig() if isinstance(value, BaseModel)}
    assert {s.model for s in found} >= {DaemonConfig, *nested}  # every top-level section, at least
    for section in found:
        if section.path:
            assert f"\n## {section.title}\n" in text
        block = reference.table(section, {})
        for name, field in section.model.model_fields.items():
            assert f"| `{name}` |" in block, (section.title, name)
            assert field.description, f"{section.title}.{name} has no description="


class Leaf(BaseModel):
    """A leaf section."""

    model_config = ConfigDict(extra="forbid")
    level: int = Field(3, ge=1, le=9, description="How deep.")


class Dot(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["dot"] = Field("dot", description="Kind.")
    x: float = Field(description="Where.")


class Ring(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["ring"] = Field("ring", description="Kind.")
    r: float = Field(gt=0, lt=10, description="Radius | size.")


Shape = Annotated[Dot | Ring, Field(discriminator="type")]


class Item(BaseModel):
    """One item."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(description="Its name.")
    leaf: Leaf = Field(default_factory=Leaf, description="Nested.")
    shapes: list[Shape] = Field(default_factory=list, description="A union of sections in a list.")
    limit: int | None = Field(None, ge=0, description="Optional with a bound.")


class Root(BaseModel):
    model_config = ConfigDict(extra="forbid")
    items: list[Item] = Field(default_factory=list, description="Items.")
    mode: Literal["a", "b"] = Field("a", description="A choice.")


def test_the_generator_walks_nested_sections_unions_and_bounds_of_any_model() -> None:
    titles = [s.title for s in reference.sections(Root)]
    assert titles == [
        "",
        "items[]",
        "items[].leaf",
        "items[].shapes[] (type: dot)",
        "items[].shapes[] (type: ring)",
    ]
    text = reference.render(Root)
    assert "| `mode` | a \\| b | `a` |  | A choice. |" in text
    assert "| `name` | str | **required** |  | Its name. |" in text
    assert "| `leaf` | [section](#itemsleaf) | [its defaults](#itemsleaf) |  | Nested. |" in text
    assert "list of [dot](#itemsshapes-type-dot) or [ring](#itemsshapes-type-ring)" in text
    assert "| `limit` | int, optional | empty | >= 0 | Optional with a bound. |" in text
    assert "| `level` | int | `3` | >= 1, <= 9 | How deep. |" in text
    assert "| `r` | float | **required** | > 0, < 10 | Radius \\| size. |" in text
    assert "## items[].shapes[] (type: ring)" in text and "- [items[].leaf](#itemsleaf)" in text


def test_check_and_write_name_the_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "CONFIG.md"
    monkeypatch.setattr(reference, "REFERENCE_PATH", target)
    assert reference.main(["--check"]) == 1
    assert reference.COMMAND in capsys.readouterr().err
    assert reference.main(["--write"]) == 0
    assert reference.main(["--check"]) == 0
    assert target.read_text(encoding="utf-8") == reference.render()
