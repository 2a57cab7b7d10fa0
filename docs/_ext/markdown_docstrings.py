"""Sphinx extension: the bits of Markdown jose_gym's docstrings use, as reStructuredText.

The env docstrings follow Gymnasium's layout (``## Description``, ``## Action Space``, ...,
with GitHub pipe tables), and some module docstrings carry pipe tables too: both read well in
the source and in ``help()``, but docutils takes a line that starts with ``|`` for a line
block. Before napoleon parses a docstring, :func:`markdown_to_rst` turns each ``## Title``
line into a rubric and each pipe table into a ``list-table``; literal blocks (after ``::``),
doctest blocks and everything else pass through unchanged.

Example:
    >>> print("\\n".join(markdown_to_rst(["## Spaces", "", "| a | b |", "|---|---|",
    ...                                   "| ``x|y`` | 2 |"])))
    .. rubric:: Spaces
    <BLANKLINE>
    .. list-table::
       :header-rows: 1
    <BLANKLINE>
       * - a
         - b
       * - ``x|y``
         - 2
    <BLANKLINE>
"""

from __future__ import annotations

import re
from typing import Any

_HEADING = re.compile(r"^(\s*)#{2,6}\s+(\S.*?)\s*#*\s*$")
_ROW = re.compile(r"^(\s*)\|.*\|\s*$")
_SEPARATOR = re.compile(r"^\s*\|(\s*:?-+:?\s*\|)+\s*$")


def split_row(row: str) -> list[str]:
    """The cells of a pipe-table row; a ``|`` inside double backquotes or escaped stays put.

    Example:
        >>> split_row("| ``a|b`` | c \\\\| d |  |")
        ['``a|b``', 'c | d', '']
    """
    cells, cell, literal, i = [], "", False, 0
    text = row.strip()[1:-1]
    while i < len(text):
        if text.startswith("``", i):
            literal, cell, i = not literal, cell + "``", i + 2
        elif text.startswith("\\|", i) and not literal:
            cell, i = cell + "|", i + 2
        elif text[i] == "|" and not literal:
            cells.append(cell.strip())
            cell, i = "", i + 1
        else:
            cell, i = cell + text[i], i + 1
    return [*cells, cell.strip()]


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _table(rows: list[str], indent: str) -> list[str]:
    out = [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
    for row in rows:
        for j, cell in enumerate(split_row(row)):
            out.append(f"{indent}   {'*' if j == 0 else ' '} - {cell}".rstrip())
    return [*out, ""]


def markdown_to_rst(lines: list[str]) -> list[str]:
    """A docstring's lines with Markdown headings as rubrics and pipe tables as list-tables."""
    out: list[str] = []
    literal_indent: int | None = None  # indentation of the line that opened a literal block
    doctest = False  # in a doctest block: from ``>>>`` to the next blank line
    i = 0
    while i < len(lines):
        line = lines[i]
        doctest = (doctest or line.lstrip().startswith(">>>")) and bool(line.strip())
        if doctest:
            out.append(line)
            i += 1
            continue
        if literal_indent is not None:
            if line.strip() and _indent(line) <= literal_indent:
                literal_indent = None
            else:
                out.append(line)
                i += 1
                continue
        heading = _HEADING.match(line)
        row = _ROW.match(line)
        if heading:
            if out and out[-1].strip():
                out.append("")
            out.extend([f"{heading[1]}.. rubric:: {heading[2]}", ""])
            i += 1
            if i < len(lines) and not lines[i].strip():
                i += 1  # the blank line after the heading is already there
            continue
        if row and i + 1 < len(lines) and _SEPARATOR.match(lines[i + 1]):
            rows = [line]
            i += 2
            while i < len(lines) and _ROW.match(lines[i]):
                rows.append(lines[i])
                i += 1
            if out and out[-1].strip():
                out.append("")
            out.extend(_table(rows, row[1]))
            if i < len(lines) and not lines[i].strip():
                i += 1
            continue
        if line.rstrip().endswith("::"):
            literal_indent = _indent(line)
        out.append(line)
        i += 1
    return out


def _process(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    lines[:] = markdown_to_rst(lines)


def setup(app: Any) -> dict[str, Any]:
    """Register the docstring pass, before napoleon's (which runs at the default priority)."""
    app.connect("autodoc-process-docstring", _process, priority=400)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
