"""Small CSV tables with a header row, as the analysis inputs use them (markers, lengths).

    for row in CsvTable(path, required=("time_s", "marker")):
        t = row.number("time_s")            # InputError naming file, line and field
        name = row.cell("marker")

Rules shared by every such file: UTF-8 (a BOM is accepted), comma separated; blank lines and
lines whose first cell starts with '#' are skipped; the first other line is the header, whose
column names are matched case-insensitively and may come in any order (extra columns are
ignored). A header without every ``required`` column is an InputError at that line. Every
mistake is an :class:`armctl.errors.InputError` naming the file, the line and the field.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from pathlib import Path

from armctl.errors import InputError
from armctl.yamlio import read_text_file

MAX_CSV_BYTES = 256 * 1024 * 1024  # a regular file of at most 256 MiB (docs/analysis.md)


def parse_number(
    text: str, *, file: str, line: int, field: str, allow_empty: bool = False
) -> float:
    """A finite float from a cell; ``allow_empty``: an empty cell is NaN (not measured)."""
    if text == "" and allow_empty:
        return math.nan
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{text!r} is not a number", file=file, line=line, field=field) from None
    if not math.isfinite(v):
        raise InputError(f"{text!r} is not finite", file=file, line=line, field=field)
    return v


class CsvRow:
    """One data row: ``cells`` (stripped) at ``line``, looked up by header column name."""

    __slots__ = ("file", "line", "cells", "header")

    def __init__(self, file: str, line: int, cells: list[str], header: dict[str, int]) -> None:
        self.file = file
        self.line = line
        self.cells = cells
        self.header = header

    def has(self, name: str) -> bool:
        """The column exists and this row has a non-empty cell in it."""
        i = self.header.get(name)
        return i is not None and i < len(self.cells) and self.cells[i] != ""

    def cell(self, name: str, default: str | None = None) -> str:
        """The cell of column ``name``; a row too short for it gives ``default``, or an
        InputError "missing value" when there is none."""
        i = self.header[name]
        if i < len(self.cells):
            return self.cells[i]
        if default is None:
            raise self.error("missing value", name)
        return default

    def number(self, name: str, *, allow_empty: bool = False, default: str | None = None) -> float:
        """The cell of column ``name`` as a finite float (see :func:`parse_number`)."""
        return parse_number(
            self.cell(name, default),
            file=self.file,
            line=self.line,
            field=name,
            allow_empty=allow_empty,
        )

    def error(self, message: str, field: str) -> InputError:
        return InputError(message, file=self.file, line=self.line, field=field)


class CsvTable:
    """The file is read when the table is made (InputError if it cannot be); iterating parses
    the header (``header`` is then set, None while there is none) and yields the data rows."""

    def __init__(self, path: str | Path, required: tuple[str, ...]) -> None:
        self.file = str(path)
        self.path = Path(path)
        self.required = required
        self.header: dict[str, int] | None = None
        self.text = read_text_file(self.path, MAX_CSV_BYTES, "CSV file")

    def __iter__(self) -> Iterator[CsvRow]:
        self.header = None
        for lineno, row in enumerate(csv.reader(self.text.splitlines()), start=1):
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            cells = [c.strip() for c in row]
            if self.header is None:
                header = {c.lower(): i for i, c in enumerate(cells)}
                missing = [c for c in self.required if c not in header]
                if missing:
                    raise InputError(
                        f"header is missing column(s) {', '.join(missing)} "
                        f"(expected {','.join(self.required)})",
                        file=self.file,
                        line=lineno,
                        field=missing[0],
                    )
                self.header = header
                continue
            yield CsvRow(self.file, lineno, cells, self.header)
