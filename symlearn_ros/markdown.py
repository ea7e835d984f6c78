"""Markdown tables for the run reports and the studies' tables (ROS-free)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def _cell(value: object) -> str:
    """``str(value)`` with ``|`` escaped as ``\\|`` (a literal bar, not a column break)."""
    text = str(value)
    if "\n" in text or "\r" in text:
        raise ValueError(f"a markdown table cell cannot hold a line break: {text!r}")
    return text.replace("|", "\\|")


def markdown_table(header: Sequence[object], rows: Iterable[Sequence[object]]) -> list[str]:
    """The lines of a GitHub markdown table: the title row, the separator row, then one line per row.

    Parameters
    ----------
    header : sequence
        The column titles.
    rows : iterable of sequence
        The cells of each row, as many as the titles. Each cell is written as ``str(cell)``, a ``|`` in it
        escaped as ``\\|``.

    Returns
    -------
    list of str
        ``| a | b |``, ``|---|---|``, then ``| 1 | 2 |``, ... (no trailing newline).

    Raises
    ------
    ValueError
        If there is no column, a row has another number of cells than there are titles, or a cell holds
        a line break.
    """
    if not header:
        raise ValueError("a markdown table needs at least one column")
    lines = ["| " + " | ".join(map(_cell, header)) + " |", "|" + "---|" * len(header)]
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise ValueError(f"row {i} of a markdown table has {len(row)} cells, the header {len(header)}: {row!r}")
        lines.append("| " + " | ".join(map(_cell, row)) + " |")
    return lines
