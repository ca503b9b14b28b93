"""LogView CSV export reader, DataExplorer's CSV export included (raw-formats section 3).

`;` separated, a header with units in brackets (German or English), decimal comma or point, space
padding; DataExplorer writes one line naming the device (`Akkumaster C4;...`) before the header. The
capacity column is the one whose unit is `[mAh]`; the file is one charge phase from 0, so its charged
mAh is that column's last value. A discharge export (voltage falling over the run, a discharge word
in the file name or device line, a negative current) is read but never gives charged mAh. A time that
goes back starts a new run (a concatenated export); a counter that falls within a run is an error.
Every good row is returned in `ChargeLog.records` with its time, voltage, current and capacity from
the `[s]`/`[sec]`, `[V]`, `[A]` and `[mAh]` columns.
"""

from __future__ import annotations

import math
import re

import numpy as np

from hopstudy.errors import HopstudyError
from hopstudy.ingest import fields
from hopstudy.ingest.icharger import (
    DISCHARGE_WORDS,
    ChargeLog,
    ChargeRun,
    build_phases,
    discharge_in_name,
    records_frame,
    torn_end_line,
)

_UNIT = re.compile(r"\[([^\]]*)\]")
_VOLTAGE_NAMES = ("spannung", "voltage", "u ")
_TIME_UNITS = ("s", "sec")
HEADER_SEARCH_LINES = 5
COUNTER_DROP_MAH = 1.0
VOLTAGE_FALL_V = 0.02
VOLTAGE_FALL_FRACTION = 0.01


def decode_text(data: bytes) -> str:
    """UTF-8 (BOM tolerated), else Latin-1 (older Windows exports)."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


class _OutOfRange(ValueError):
    pass


def _number(text: str, rng: fields.Range) -> float:
    """A plain decimal (comma or point) inside the column's plausible range (`fields`), else ValueError."""
    value = fields.decimal(text, decimal_comma=True)
    if value is None:
        raise ValueError(text)
    if not rng.holds(value):
        raise _OutOfRange(text)
    return value


def _is_header(line: str) -> bool:
    return ";" in line and "[mah]" in line.replace(" ", "").lower()


def header_index(lines: list[str]) -> int | None:
    """The index of the header row among the first lines (a device line may come before it)."""
    for idx, line in enumerate(lines[:HEADER_SEARCH_LINES]):
        if _is_header(line):
            return idx
    return None


def looks_like_logview(head: str) -> bool:
    lines = head.lstrip("\ufeff").split("\n")
    return header_index([line.rstrip("\r") for line in lines]) is not None


def _discharge_evidence(path: object, device: str | None, voltage: np.ndarray, current: np.ndarray
                        ) -> str | None:
    """Why these rows are a discharge, not a charge: the name, the device line, the voltage, the current."""
    named = discharge_in_name(path)
    if named:
        return named
    if device and any(w in device.lower() for w in DISCHARGE_WORDS):
        return f"the device line says {device.strip()!r}"
    v = voltage[np.isfinite(voltage)]
    if v.size >= 2:
        edge = max(1, v.size // 20)
        start, end = float(np.median(v[:edge])), float(np.median(v[-edge:]))
        if end < start - max(VOLTAGE_FALL_V, VOLTAGE_FALL_FRACTION * abs(start)):
            return f"the voltage falls from {v[0]:.3f} to {v[-1]:.3f} V over the run (a charge's rises)"
    i = current[np.isfinite(current)]
    if i.size and np.count_nonzero(i < 0) > i.size / 2:
        return f"the current is negative in {np.count_nonzero(i < 0)} of {i.size} rows"
    return None


def read_logview_csv(data: bytes, path: object = "<logview csv>") -> ChargeLog:
    """Parse a LogView (or DataExplorer) CSV export; rows with a field that is not a number are skipped
    and counted. A counter that falls within a run of a charge export is an error naming the line."""
    lines = decode_text(data).split("\n")
    if lines and lines[-1].strip() == "":
        lines.pop()
    if not lines:
        raise HopstudyError(f"{path}:1: empty file")
    lines[0] = lines[0].lstrip("\ufeff")
    head = header_index([line.rstrip("\r") for line in lines])
    if head is None:
        raise HopstudyError(f"{path}:1: no column with the unit [mAh] in the header")
    device_lines = [line.strip() for line in lines[:head] if line.strip()]
    device = device_lines[0].split(";")[0].strip() if device_lines else None
    header = [h.strip() for h in lines[head].rstrip("\r").split(";")]
    units = [(_UNIT.search(h).group(1).strip() if _UNIT.search(h) else "") for h in header]
    cap = next(i for i, u in enumerate(units) if u.lower() == "mah")
    volt = next((i for i, (h, u) in enumerate(zip(header, units))
                 if u == "V" and h.lower().startswith(_VOLTAGE_NAMES)),
                next((i for i, u in enumerate(units) if u == "V"), None))
    time_col = next((i for i, u in enumerate(units) if u.lower() in _TIME_UNITS), None)
    amp_col = next((i for i, u in enumerate(units) if u == "A"), None)
    damaged: list[tuple[int, str, str]] = []
    rows: list[tuple[int, float, float, float, float]] = []
    nan = math.nan
    for idx, raw in enumerate(lines[head + 1:], start=head + 2):
        text = raw.rstrip("\r")
        if not text.strip():
            continue
        parts = text.split(";")
        if len(parts) != len(header):
            damaged.append((idx, f"{len(parts)} fields, the header has {len(header)}", text[:80]))
            continue
        try:
            value = _number(parts[cap], fields.CHARGER_CAPACITY_MAH)
            voltage = _number(parts[volt], fields.CHARGER_VOLTAGE_V) if volt is not None else nan
            time_s = _number(parts[time_col], fields.CHARGER_TIME_S) if time_col is not None else nan
            current = _number(parts[amp_col], fields.CHARGER_CURRENT_A) if amp_col is not None else nan
        except ValueError as exc:
            why = "a value out of range" if isinstance(exc, _OutOfRange) else "a field that is not a number"
            damaged.append((idx, why, text[:80]))
            continue
        rows.append((idx, time_s, voltage, current, value))
    n = len(rows)
    cols = np.array(rows, dtype=np.float64).reshape(n, 5)
    line_no, t, v, i, c = cols[:, 0].astype(np.int64), cols[:, 1], cols[:, 2], cols[:, 3], cols[:, 4]
    run_of = np.ones(n, np.int32)
    if n > 1 and time_col is not None:
        run_of += np.concatenate([[0], np.cumsum(np.diff(t) < 0)]).astype(np.int32)
    evidence = _discharge_evidence(path, " ".join(device_lines) or None, v, i) if n else None
    runs = []
    for r in np.unique(run_of):
        sel = run_of == r
        ln, rc = line_no[sel], c[sel]
        if evidence is None:
            falls = np.flatnonzero(np.diff(rc) < -COUNTER_DROP_MAH)
            if falls.size:
                k = int(falls[0])
                raise HopstudyError(f"{path}:{ln[k + 1]}: the counter drops from {rc[k]:g} to {rc[k + 1]:g} mAh"
                                    f" (line {ln[k]} to {ln[k + 1]}); a charge export's counter only rises")
        phases = build_phases(ln, None, t[sel], i[sel], v[sel], rc, "discharge" if evidence else "charge")
        runs.append(ChargeRun(int(r), int(ln[0]), int(ln[-1]), int(sel.sum()), phases, float(rc[-1])))
    records = records_frame(line_no, run_of, time_s=t, battery_v=v, current_a=i, capacity_mah=c)
    return ChargeLog("logview", device, None, None, len(lines), n, 0, tuple(runs), tuple(damaged), records,
                     evidence, torn_end_line(data, len(lines), damaged))
