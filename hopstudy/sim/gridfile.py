"""Sweep grid and results CSVs through the csv module, so that `hopstudy sweep` of a grid file runs
without pandas.

A plain grid file (UTF-8 without a byte-order mark; no quotes, NUL bytes, blank or ragged lines; no
blank at the start of a cell; distinct, non-empty column names; each number column's cell empty or a
plain decimal number) reads here into exactly the values sweep.read_grid gets from it, and the results
CSV written here has the bytes of pandas' `to_csv` of sweep.run_sweep's results (numbers as numpy
prints a float64, empty for NaN, csv.QUOTE_MINIMAL, os.linesep). Any other grid file goes to
sweep.read_grid, which takes what pandas takes.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopstudy.sim.sweep import (
    DETAIL_COLUMNS,
    NUMBER_COLUMNS,
    PLAIN_NUMBER,
    RESULT_COLUMNS,
    grid_number,
    read_grid_bytes,
)


@dataclass(frozen=True)
class PlainGrid:
    """A plain grid file's header (names stripped) and rows of cells as written."""

    source: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]

    def records(self) -> list[dict[str, str]]:
        return [dict(zip(self.columns, row, strict=True)) for row in self.rows]

    def column(self, name: str) -> np.ndarray:
        """A column as sweep.read_grid has it: floats (NaN when empty) for a number column, else text."""
        i = self.columns.index(name)
        if name in NUMBER_COLUMNS:
            return np.array([grid_number(row[i]) for row in self.rows], dtype=np.float64)
        return np.array([row[i] for row in self.rows], dtype=object)


def read_plain_grid(path: str | Path) -> PlainGrid | None:
    """The grid file at `path` when it is plain (see the module), else None."""
    path = Path(path)
    data = read_grid_bytes(path)
    if data.startswith(b"\xef\xbb\xbf") or b'"' in data or b"\0" in data:
        return None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return None
    lines = list(csv.reader(io.StringIO(text, newline="")))
    if len(lines) < 2:
        return None
    header = lines[0]
    names = tuple(name.strip() for name in header)
    if "" in names or len(set(names)) != len(names) or len(set(header)) != len(header):
        return None
    numbers = [i for i, name in enumerate(names) if name in NUMBER_COLUMNS]
    for cells in lines:
        if len(cells) != len(names) or any(cell[:1].isspace() for cell in cells):
            return None
    for cells in lines[1:]:
        for i in numbers:
            value = cells[i].strip()
            if value and not PLAIN_NUMBER.fullmatch(value):
                return None
    return PlainGrid(str(path), names, tuple(tuple(cells) for cells in lines[1:]))


def results_columns(grid: PlainGrid, computed: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """sweep.run_sweep's columns for `grid`: the grid's in order (but those named like results), then
    the computed ones."""
    replaced = {*RESULT_COLUMNS, *DETAIL_COLUMNS}
    columns = {name: grid.column(name) for name in grid.columns if name not in replaced}
    columns.update(computed)
    return columns


def _cells(values: np.ndarray) -> Sequence[str]:
    if values.dtype.kind == "f":
        text = values.astype(str)
        text[np.isnan(values)] = ""
        return text.tolist()
    if values.dtype.kind in "iub":
        return values.astype(str).tolist()
    return ["" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v) for v in values]


def write_results_csv(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    """The results CSV of `columns` (names to arrays of one length), as pandas' to_csv writes it."""
    cells = [_cells(np.asarray(values)) for values in columns.values()]
    with open(path, "w", encoding="utf-8", newline="") as handle:
        writer = csv.writer(handle, lineterminator=os.linesep, quoting=csv.QUOTE_MINIMAL)
        writer.writerow(list(columns))
        writer.writerows(zip(*cells, strict=True))
