"""LogView CSV export reader (raw-formats section 3).

`;` separated, a header with units in brackets (German or English), decimal comma, space padding.
The capacity column is the one whose unit is `[mAh]`; the file is one charge phase from 0, so its
charged mAh is that column's last value. Every good row is returned in `ChargeLog.records` with its
time, voltage, current and capacity from the `[s]`, `[V]`, `[A]` and `[mAh]` columns.
"""

from __future__ import annotations

import math
import re

import numpy as np

from hopstudy.errors import HopstudyError
from hopstudy.ingest import fields
from hopstudy.ingest.icharger import ChargeLog, ChargeRun, records_frame

_UNIT = re.compile(r"\[([^\]]*)\]")
_VOLTAGE_NAMES = ("spannung", "voltage", "u ")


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


def looks_like_logview(head: str) -> bool:
    first = head.lstrip("\ufeff").split("\n", 1)[0]
    return ";" in first and "[mAh]" in first.replace(" ", "")


def read_logview_csv(data: bytes, path: object = "<logview csv>") -> ChargeLog:
    """Parse a LogView CSV export; rows with a field that is not a number are skipped and counted."""
    lines = decode_text(data).split("\n")
    if lines and lines[-1].strip() == "":
        lines.pop()
    if not lines:
        raise HopstudyError(f"{path}:1: empty file")
    header = [h.strip() for h in lines[0].rstrip("\r").split(";")]
    units = [(_UNIT.search(h).group(1).strip() if _UNIT.search(h) else "") for h in header]
    cap_cols = [i for i, u in enumerate(units) if u.lower() == "mah"]
    if not cap_cols:
        raise HopstudyError(f"{path}:1: no column with the unit [mAh] in the header")
    cap = cap_cols[0]
    volt = next((i for i, (h, u) in enumerate(zip(header, units))
                 if u == "V" and h.lower().startswith(_VOLTAGE_NAMES)),
                next((i for i, u in enumerate(units) if u == "V"), None))
    time_col = next((i for i, u in enumerate(units) if u == "s"), None)
    amp_col = next((i for i, u in enumerate(units) if u == "A"), None)
    damaged: list[tuple[int, str, str]] = []
    first_line = last_line = None
    last_cap = None
    last_v = None
    n = 0
    rows: list[tuple[int, float, float, float, float]] = []
    nan = math.nan
    for idx, raw in enumerate(lines[1:], start=2):
        text = raw.rstrip("\r")
        if not text.strip():
            continue
        parts = text.split(";")
        if len(parts) != len(header):
            damaged.append((idx, f"{len(parts)} fields, the header has {len(header)}", text[:80]))
            continue
        try:
            value = _number(parts[cap], fields.CHARGER_CAPACITY_MAH)
            voltage = _number(parts[volt], fields.CHARGER_VOLTAGE_V) if volt is not None else None
            time_s = _number(parts[time_col], fields.CHARGER_TIME_S) if time_col is not None else nan
            current = _number(parts[amp_col], fields.CHARGER_CURRENT_A) if amp_col is not None else nan
        except ValueError as exc:
            why = "a value out of range" if isinstance(exc, _OutOfRange) else "a field that is not a number"
            damaged.append((idx, why, text[:80]))
            continue
        first_line = idx if first_line is None else first_line
        last_line = idx
        last_cap, last_v = value, voltage
        n += 1
        rows.append((idx, time_s, nan if voltage is None else voltage, current, value))
    runs = ()
    if n:
        runs = (ChargeRun(1, first_line, last_line, n, 1, 0.0, last_cap, last_v, last_cap),)
    cols = np.array(rows, dtype=np.float64).reshape(n, 5)
    records = records_frame(cols[:, 0].astype(np.int64), np.ones(n, np.int32), time_s=cols[:, 1],
                            battery_v=cols[:, 2], current_a=cols[:, 3], capacity_mah=cols[:, 4])
    return ChargeLog("logview", None, None, None, len(lines), n, 0, runs, tuple(damaged), records)
