"""The docs' Markdown renders as written (issue 25: step lists ran into one paragraph
on the site, two sections were numbered 8).

Python-Markdown (what mkdocs uses) starts a list only after a blank line and nests one
only at 4 spaces of indentation; these checks read the sources, so they need no mkdocs.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = sorted((REPO / "docs").glob("*.md"))
ITEM = re.compile(r"^(\d+\.|[-*+]) ")
NESTED = re.compile(r"^ {1,3}[-*+] ")
#: a line a list may follow directly: another item, a continuation, a table, heading, HTML
OPENER = re.compile(r"^\s*(\d+\.|[-*+]) |^\s|^[|#<]")


def _prose(path: Path) -> list[tuple[int, str]]:
    """(line number, text) of the lines outside fenced code blocks."""
    out, fence = [], False
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if line.lstrip().startswith("```"):
            fence = not fence
        elif not fence:
            out.append((n, line))
    return out


@pytest.mark.parametrize("path", PAGES, ids=lambda p: p.name)
def test_lists_start_after_a_blank_line(path):
    lines = _prose(path)
    bad = [
        f"{path.name}:{n}: {line[:50]!r} follows a paragraph line; add a blank line"
        for (_, prev), (n, line) in zip(lines, lines[1:])
        if ITEM.match(line) and prev.strip() and not OPENER.match(prev)
    ]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path", PAGES, ids=lambda p: p.name)
def test_nested_lists_are_indented_four_spaces(path):
    bad = [f"{path.name}:{n}: {line[:50]!r}" for n, line in _prose(path) if NESTED.match(line)]
    assert not bad, "nested items need 4 spaces:\n" + "\n".join(bad)


@pytest.mark.parametrize("path", PAGES, ids=lambda p: p.name)
def test_section_numbers_are_unique(path):
    numbers = [m.group(1) for _, line in _prose(path) if (m := re.match(r"^## (\d+)\. ", line))]
    assert len(numbers) == len(set(numbers)), f"{path.name}: sections numbered {numbers}"
