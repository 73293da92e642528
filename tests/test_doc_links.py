"""No relative link in the repository's markdown points at a file or folder that does not exist.

Links with a scheme (``https://``, ``mailto:``, ...) and anchors alone (``#section``) are not
checked; for ``FILE#anchor`` the file is. Code spans and fenced code blocks are not links.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {".venv", "node_modules", ".pytest_cache", ".git", ".mypy_cache", ".ruff_cache", "test-artifacts"}

FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,}).*?^ {0,3}\1[ \t]*$", re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r"(`+)(?!`).*?(?<!`)\1(?!`)", re.DOTALL)
INLINE = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*(<[^>]*>|[^\s()]*(?:\([^\s()]*\)[^\s()]*)*)")
REFERENCE = re.compile(r"^ {0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)", re.MULTILINE)
SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def markdown_files() -> list[Path]:
    return sorted(
        path
        for path in ROOT.rglob("*.md")
        if not any(part in SKIP_DIRS or part.endswith(".egg-info") for part in path.relative_to(ROOT).parts)
    )


def link_targets(text: str) -> list[str]:
    """Every link target in a markdown text, outside code."""
    text = FENCE.sub("", text)
    text = CODE_SPAN.sub("", text)
    found = [m.group(1) for m in INLINE.finditer(text)] + [m.group(1) for m in REFERENCE.finditer(text)]
    return [t[1:-1] if t.startswith("<") else t for t in found]


def broken_links(path: Path) -> list[str]:
    broken = []
    for target in link_targets(path.read_text(encoding="utf-8")):
        if not target or target.startswith("#") or SCHEME.match(target):
            continue
        file_part = re.split(r"[#?]", target, maxsplit=1)[0]
        if not file_part:
            continue
        base = ROOT if file_part.startswith("/") else path.parent
        if not (base / file_part.lstrip("/")).exists():
            broken.append(target)
    return broken


def test_the_link_finder_sees_links_and_skips_code() -> None:
    text = (
        "[a](docs/A.md) ![img](docs/x.png) [b](<with space.md>) [c](B.md#part) [d](#anchor)\n"
        "`[no](code.md)` [e][ref]\n\n```\n[no](fenced.md)\n```\n[ref]: ref.md\n[f](https://x.org/y)\n"
    )
    assert link_targets(text) == [
        "docs/A.md",
        "docs/x.png",
        "with space.md",
        "B.md#part",
        "#anchor",
        "https://x.org/y",
        "ref.md",
    ]


@pytest.mark.parametrize("path", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path: Path) -> None:
    assert broken_links(path) == [], f"{path.relative_to(ROOT)}: broken relative links"
