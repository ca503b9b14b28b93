"""Experiment sheet reader (raw-formats section 1), and the CSV helpers the calibration reader shares.

Sheets are small hand-written files: a bad row is an error naming the file, line and reason (nothing
is guessed). Extra columns are accepted (the plan's run sheet adds condition columns); a run-sheet
row that was never filled in (only the id and plan columns) is a planned experiment not yet run.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import math
from dataclasses import dataclass

import pandas as pd

from hopstudy.errors import HopstudyError

SHEET_REQUIRED = ("experiment_id", "date", "starts", "jumps", "duration_min")
SHEET_RUN_FIELDS = ("date", "charged_mah", "charger_log", "pot_log", "starts", "jumps", "duration_min")
CONDITION_COLUMNS = ("code", "foot_radius_m", "extension_gain", "controller", "ad_gain")
_YES = {"yes", "y", "true", "1"}
_NO = {"no", "n", "false", "0"}


@dataclass(frozen=True)
class Table:
    """Rows of a CSV with their physical line numbers."""

    columns: tuple[str, ...]
    rows: tuple[tuple[int, dict[str, str]], ...]
    lines_total: int


def decode_csv(data: bytes, path: object) -> str:
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise HopstudyError(f"{path}:{line}: not UTF-8 text") from None


def read_table(data: bytes, path: object) -> Table:
    text = decode_csv(data, path)
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise HopstudyError(f"{path}:1: empty file (a header row is required)") from None
    except csv.Error as exc:
        raise HopstudyError(f"{path}:1: {exc}") from None
    columns = tuple(h.strip() for h in header)
    if len(set(columns)) != len(columns):
        raise HopstudyError(f"{path}:1: repeated column names in the header")
    rows = []
    start = reader.line_num + 1
    try:
        for record in reader:
            line = start
            start = reader.line_num + 1
            if not any(v.strip() for v in record):
                continue
            if len(record) > len(columns):
                raise HopstudyError(f"{path}:{line}: {len(record)} fields, the header has {len(columns)}")
            record = record + [""] * (len(columns) - len(record))
            rows.append((line, {c: v.strip() for c, v in zip(columns, record)}))
    except csv.Error as exc:
        raise HopstudyError(f"{path}:{start}: {exc}") from None
    lines_total = text.count("\n") + (0 if text.endswith("\n") or not text else 1)
    return Table(columns, tuple(rows), lines_total)


def _require(table: Table, needed: tuple[str, ...], path: object, what: str) -> None:
    missing = [c for c in needed if c not in table.columns]
    if missing:
        raise HopstudyError(f"{path}:1: {what} header lacks column(s) {', '.join(missing)}")


def to_float(value: str, name: str, path: object, line: int, *, positive: bool = False) -> float:
    try:
        out = float(value)
    except ValueError:
        raise HopstudyError(f"{path}:{line}: {name} {value!r} is not a number") from None
    if not math.isfinite(out):
        raise HopstudyError(f"{path}:{line}: {name} {value!r} is not a finite number")
    if positive and out <= 0:
        raise HopstudyError(f"{path}:{line}: {name} must be positive, got {value}")
    return out


def to_int(value: str, name: str, path: object, line: int, minimum: int) -> int:
    try:
        out = int(value)
    except ValueError:
        raise HopstudyError(f"{path}:{line}: {name} {value!r} is not a whole number") from None
    if out < minimum:
        raise HopstudyError(f"{path}:{line}: {name} must be at least {minimum}, got {out}")
    return out


def to_date(value: str, path: object, line: int) -> dt.date:
    try:
        return dt.date.fromisoformat(value)
    except ValueError:
        raise HopstudyError(f"{path}:{line}: date {value!r} is not an ISO date (YYYY-MM-DD)") from None


def to_bool(value: str, name: str, path: object, line: int) -> bool | None:
    v = value.strip().lower()
    if not v:
        return None
    if v in _YES:
        return True
    if v in _NO:
        return False
    raise HopstudyError(f"{path}:{line}: {name} must be yes or no, got {value!r}")


def read_sheet(data: bytes, path: object = "<sheet>") -> tuple[pd.DataFrame, int]:
    """Experiment rows (one per run) and the file's line count."""
    table = read_table(data, path)
    _require(table, SHEET_REQUIRED, path, "experiment sheet")
    out = []
    for line, row in table.rows:
        exp = row["experiment_id"]
        if not exp:
            raise HopstudyError(f"{path}:{line}: experiment_id is empty")
        if not any(row.get(c, "") for c in SHEET_RUN_FIELDS):
            continue
        for c in SHEET_REQUIRED[1:]:
            if not row[c]:
                raise HopstudyError(f"{path}:{line}: {c} is empty for {exp}")
        charged = row.get("charged_mah", "")
        rec = {
            "line_no": line,
            "experiment_id": exp,
            "date": to_date(row["date"], path, line),
            "starts": to_int(row["starts"], "starts", path, line, 1),
            "jumps": to_int(row["jumps"], "jumps", path, line, 1),
            "duration_min": to_float(row["duration_min"], "duration_min", path, line, positive=True),
            "sheet_charged_mah": to_float(charged, "charged_mah", path, line) if charged else None,
            "charger_log": row.get("charger_log", "") or None,
            "pot_log": row.get("pot_log", "") or None,
            "rail_ok": to_bool(row.get("rail_ok", ""), "rail_ok", path, line),
            "oiled": to_bool(row.get("oiled", ""), "oiled", path, line),
            "notes": row.get("notes", "") or None,
        }
        rec["unplanned"] = (rec["notes"] or "").lower().startswith("unplanned:")
        for c in CONDITION_COLUMNS:
            value = row.get(c, "")
            if c in ("foot_radius_m", "extension_gain", "ad_gain"):
                rec[f"sheet_{c}"] = to_float(value, c, path, line) if value else None
            else:
                rec[f"sheet_{c}"] = value or None
        out.append(rec)
    columns = ["line_no", "experiment_id", "date", "starts", "jumps", "duration_min", "sheet_charged_mah",
               "charger_log", "pot_log", "rail_ok", "oiled", "notes", "unplanned"] + [
        f"sheet_{c}" for c in CONDITION_COLUMNS]
    return pd.DataFrame(out, columns=columns), table.lines_total
