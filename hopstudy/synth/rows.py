"""Rows of non-negative integers as ASCII text, vectorised: the serial formats' lines (`seq,t_ms,counts`,
`$1;1;...;` records) written a digit column at a time over blocks of rows, never a Python loop per line.
The bytes are exactly what `str()` of each field, joined, gives."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np

from hopstudy.errors import HopstudyError


def _digits(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right-aligned ASCII digits (N, W) of non-negative ints and the mask of significant ones."""
    v = np.asarray(values).astype(np.uint32)
    width = len(str(int(v.max()))) if v.size else 1
    chars = np.empty((v.size, width), dtype=np.uint8)
    ndig = np.ones(v.size, dtype=np.int64)
    for w in range(width - 1, -1, -1):
        q = v // 10
        chars[:, w] = (v - q * 10).astype(np.uint8) + 48
        v = q
        if w:
            ndig += v > 0
    mask = np.arange(width)[None, :] >= (width - ndig)[:, None]
    return chars, mask


def _format_masked(values: Sequence[np.ndarray], prefix: bytes, seps: Sequence[bytes]) -> np.ndarray:
    """Rows of `values` as bytes by fixed-width digits and a mask: any mix of field widths, slower."""
    n = len(values[0])

    def constant(text: bytes) -> np.ndarray:
        return np.broadcast_to(np.frombuffer(text, dtype=np.uint8), (n, len(text)))

    parts, masks = [constant(prefix)], [np.ones((n, len(prefix)), dtype=bool)]
    for col, sep in zip(values, seps):
        d, m = _digits(col)
        parts += [d, constant(sep)]
        masks += [m, np.ones((n, len(sep)), dtype=bool)]
    return np.concatenate(parts, axis=1)[np.concatenate(masks, axis=1)]


_POW10 = tuple(10**k for k in range(1, 10))
_TEN_THOUSAND = np.uint32(10_000)
_HUNDRED = np.uint32(100)


def _ascii_table(width: int, dtype) -> np.ndarray:
    """The zero-padded ASCII digits of 0 .. 10**width - 1, one `dtype` word each (bytes in text order)."""
    powers = 10 ** np.arange(width - 1, -1, -1)
    digits = 48 + np.arange(10**width)[:, None] // powers % 10
    return np.ascontiguousarray(digits, dtype=np.uint8).view(dtype).ravel()


_ASCII4 = _ascii_table(4, np.uint32)
_ASCII2 = _ascii_table(2, np.uint16)
BLOCK_ROWS = 16384  # rows per block: every temporary is small enough to be reused, not faulted in anew
_MAX_RUNS = 16  # a block with more changes of field widths than this is formatted by the mask instead
_MAX_FIELD = 10  # digits of the largest uint32


def _as_uint32(v: np.ndarray) -> np.ndarray:
    return v if v.dtype == np.uint32 else v.astype(np.uint32)


def _n_digits(v: np.ndarray) -> np.ndarray:
    """Decimal digits of each of `v` (uint32): one comparison per power of ten inside the block's range."""
    lo, hi = (int(v.min()), int(v.max())) if v.size else (0, 0)
    n = np.full(v.size, len(str(lo)), dtype=np.uint8)
    for p in _POW10:
        if p > hi:
            break
        if p > lo:
            n += v >= np.uint32(p)
    return n


def _column(run: np.ndarray, line: int, pos: int, dtype) -> np.ndarray:
    """Column `pos` of every line of `run` (lines of `line` bytes) as a strided, possibly unaligned,
    `dtype` array: one store writes 1, 2 or 4 bytes of each line."""
    return np.ndarray((run.size // line,), dtype=dtype, buffer=run, offset=pos, strides=(line,))


def _put_digits(run: np.ndarray, line: int, end: int, v: np.ndarray, width: int) -> None:
    """The `width` digits of each of `v` (all exactly that wide) into bytes end - width .. end - 1 of
    every line: four at a time from a table, then two, then one."""
    for size, base, table, dtype in ((4, _TEN_THOUSAND, _ASCII4, np.uint32), (2, _HUNDRED, _ASCII2, np.uint16)):
        while width >= size:
            q = v // base if width > size else None
            low = v if q is None else v - q * base
            _column(run, line, end - size, dtype)[:] = table.take(low.astype(np.intp))
            v = q
            end -= size
            width -= size
    if width:
        _column(run, line, end - 1, np.uint8)[:] = v.astype(np.uint8) + np.uint8(48)


class IntRows:
    """Rows of non-negative ints as text, `prefix`, then each field followed by its separator (by
    default `a,b,c\\n`), in one byte buffer; the fields are taken as uint32, as the serial formats'
    are. Built block by block: the rows of a block that share their field widths are lines of one
    length, filled a field at a time. `block(a, b)` gives the columns' values of rows a .. b - 1;
    `offsets[r]` is where row r starts."""

    def __init__(self, block: Callable[[int, int], list[np.ndarray]], n_rows: int, n_columns: int,
                 prefix: bytes = b"", seps: Sequence[bytes] | None = None):
        seps = [b","] * (n_columns - 1) + [b"\n"] if seps is None else list(seps)
        if len(seps) != n_columns:
            raise HopstudyError(f"rows: {n_columns} columns need {n_columns} separators, got {len(seps)}")
        fixed = len(prefix) + sum(len(sep) for sep in seps)
        self.offsets = np.zeros(n_rows + 1, dtype=np.int64)
        buffer = np.empty(n_rows * (_MAX_FIELD * n_columns + fixed), dtype=np.uint8)  # untouched pages cost nothing
        for a in range(0, n_rows, BLOCK_ROWS):
            b = min(a + BLOCK_ROWS, n_rows)
            values = [_as_uint32(v) for v in block(a, b)]
            widths = [_n_digits(v) for v in values]
            length = np.full(b - a, fixed, dtype=np.int64)
            for w in widths:
                length += w
            ends = self.offsets[a + 1: b + 1]
            np.cumsum(length, out=ends)
            ends += self.offsets[a]
            _fill(buffer[self.offsets[a]: self.offsets[b]], values, widths, ends - self.offsets[a], prefix, seps)
        self.buffer = buffer[: self.offsets[-1]]

    def row(self, r: int) -> bytes:
        return self.buffer[self.offsets[r]: self.offsets[r + 1]].tobytes()


def _fill(out: np.ndarray, values: list[np.ndarray], widths: list[np.ndarray], ends: np.ndarray,
          prefix: bytes, seps: Sequence[bytes]) -> None:
    """One block's rows into `out`; `ends` are where each row ends in it."""
    change = np.zeros(max(values[0].size - 1, 0), dtype=bool)
    for w in widths:
        change |= w[1:] != w[:-1]
    changes = np.flatnonzero(change) + 1
    if changes.size > _MAX_RUNS:
        out[:] = _format_masked(values, prefix, seps)
        return
    bounds = [0, *changes.tolist(), values[0].size]
    for ra, rb in itertools.pairwise(bounds):
        start = int(ends[ra - 1]) if ra else 0
        run = out[start: int(ends[rb - 1])]
        run_widths = [int(w[ra]) for w in widths]
        line = (int(ends[ra]) - start) if rb > ra else 0
        _put_text(run, line, 0, prefix)
        pos = len(prefix)
        for v, width, sep in zip(values, run_widths, seps):
            _put_digits(run, line, pos + width, v[ra:rb], width)
            pos += width
            _put_text(run, line, pos, sep)
            pos += len(sep)


def _put_text(run: np.ndarray, line: int, pos: int, text: bytes) -> None:
    for i, byte in enumerate(text):
        _column(run, line, pos + i, np.uint8)[:] = byte


def format_rows(columns: Sequence[np.ndarray]) -> tuple[bytes, np.ndarray]:
    """CSV rows `a,b,c\\n` of non-negative ints, vectorised; returns the bytes and each row's length."""
    columns = [np.asarray(c) for c in columns]
    body = IntRows(lambda a, b: [c[a:b] for c in columns], len(columns[0]), len(columns))
    return body.buffer.tobytes(), np.diff(body.offsets)
