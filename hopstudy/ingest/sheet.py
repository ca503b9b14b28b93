"""Experiment sheet reader (raw-formats section 1), and the CSV helpers the calibration reader shares.

Sheets are small hand-written files: a bad row is an error naming the file, line and reason (nothing
is guessed, and every bad row is listed at once, so one pass fixes the sheet); every row is one line,
and numbers and ids are checked against `fields`. Extra columns are accepted (the plan's run sheet adds
condition columns); a run-sheet row that was never filled in (only the id and plan columns) is a
planned experiment not yet run.
"""

from __future__ import annotations

import csv
import datetime as dt
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

from hopstudy.errors import HopstudyError, RowErrors
from hopstudy.ingest import fields

SHEET_REQUIRED = ("experiment_id", "date", "starts", "jumps", "duration_min")
SHEET_RUN_FIELDS = ("date", "charged_mah", "charger_log", "pot_log", "starts", "jumps", "duration_min")
CONDITION_COLUMNS = ("code", "foot_radius_m", "extension_gain", "controller", "ad_gain")
_CONDITION_RANGES = {"foot_radius_m": fields.FOOT_RADIUS_M, "extension_gain": fields.GAIN, "ad_gain": fields.GAIN}
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")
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


def _fields(line: str, path: object, line_no: int) -> list[str]:
    """The fields of one physical line; a quote left open, text after a closing quote or a control
    character is an error (a row never runs on into the next line, so none can swallow the ones after)."""
    line = line.removesuffix("\r")
    bad = _CONTROL.search(line)
    if bad:
        raise HopstudyError(f"{path}:{line_no}: control character {bad.group()!r} in the row (binary data or"
                            " broken line ends?)")
    try:
        record = next(csv.reader([line], strict=True), [])
    except csv.Error as exc:
        text = str(exc)
        if "unexpected end of data" in text:
            why = "unbalanced quote: a quoted field has no closing quote on this line"
        elif "expected after" in text:
            why = "text after a closing quote (a quoted field must be the whole field)"
        else:
            why = text
        raise HopstudyError(f"{path}:{line_no}: {why}") from None
    return record


def read_table(data: bytes, path: object, bad: RowErrors | None = None) -> Table:
    """The header and the rows, strictly: each row one line with exactly the header's fields. An
    unbalanced quote, a row with too few or too many fields, or a last row with no line end (a
    truncated file) is an error naming its line (every such row is listed); nothing is padded, merged
    or guessed. With `bad` given, bad rows are kept there and left out, for the caller to raise."""
    text = decode_csv(data, path)
    lines = text.split("\n")
    ended = lines[-1] == ""
    if ended:
        lines.pop()
    if not lines or not lines[0].strip():
        raise HopstudyError(f"{path}:1: empty file (a header row is required)")
    columns = tuple(h.strip() for h in _fields(lines[0], path, 1))
    if len(set(columns)) != len(columns):
        raise HopstudyError(f"{path}:1: repeated column names in the header")
    rows = []
    own = bad is None
    bad = RowErrors() if bad is None else bad
    for line, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        with bad.row(line):
            record = _fields(raw, path, line)
            if line == len(lines) and not ended:
                raise HopstudyError(f"{path}:{line}: the last row has no line end (is the file truncated?); end"
                                    " the file with a line break if the row is complete")
            if len(record) != len(columns):
                raise HopstudyError(f"{path}:{line}: {len(record)} fields, the header has {len(columns)}")
            if any(v.strip() for v in record):
                rows.append((line, {c: v.strip() for c, v in zip(columns, record)}))
    if own:
        bad.check()
    return Table(columns, tuple(rows), len(lines))


def _require(table: Table, needed: tuple[str, ...], path: object, what: str) -> None:
    missing = [c for c in needed if c not in table.columns]
    if missing:
        raise HopstudyError(f"{path}:1: {what} header lacks column(s) {', '.join(missing)}")


def to_date(value: str, path: object, line: int) -> dt.date:
    try:
        return dt.date.fromisoformat(value)
    except ValueError:
        raise HopstudyError(f"{path}:{line}: date {fields.shown(repr(value))} is not an ISO date (YYYY-MM-DD)") from None


def to_bool(value: str, name: str, path: object, line: int) -> bool | None:
    v = value.strip().lower()
    if not v:
        return None
    if v in _YES:
        return True
    if v in _NO:
        return False
    raise HopstudyError(f"{path}:{line}: {name} must be yes or no, got {fields.shown(repr(value))}")


def read_sheet(data: bytes, path: object = "<sheet>", bad: RowErrors | None = None) -> tuple[pd.DataFrame, int]:
    """Experiment rows (one per run) and the file's line count. Every bad row is an error naming its
    line, all raised together; with `bad` given they are kept there instead (the ingest stage adds its
    own checks of the good rows, so the lab sees every bad row of the sheet at once)."""
    import pandas as pd
    own = bad is None
    bad = RowErrors() if bad is None else bad
    table = read_table(data, path, bad)
    _require(table, SHEET_REQUIRED, path, "experiment sheet")
    out = []
    for line, row in table.rows:
        with bad.row(line):
            rec = _sheet_row(row, path, line)
            if rec is not None:
                out.append(rec)
    if own:
        bad.check()
    columns = ["line_no", "experiment_id", "date", "starts", "jumps", "duration_min", "sheet_charged_mah",
               "charger_log", "pot_log", "rail_ok", "oiled", "notes", "unplanned"] + [
        f"sheet_{c}" for c in CONDITION_COLUMNS]
    return pd.DataFrame(out, columns=columns), table.lines_total


def _sheet_row(row: dict[str, str], path: object, line: int) -> dict | None:
    """One sheet row as a run record (None for a planned row not filled in yet); the first bad field is
    an error naming the line."""
    exp = row["experiment_id"]
    if not exp:
        raise HopstudyError(f"{path}:{line}: experiment_id is empty")
    fields.experiment_id(exp, path, line)
    if not any(row.get(c, "") for c in SHEET_RUN_FIELDS):
        return None
    for c in SHEET_REQUIRED[1:]:
        if not row[c]:
            raise HopstudyError(f"{path}:{line}: {c} is empty for {exp}")
    charged = row.get("charged_mah", "")
    rec = {
        "line_no": line,
        "experiment_id": exp,
        "date": to_date(row["date"], path, line),
        "starts": fields.whole(row["starts"], fields.STARTS, "starts", path, line),
        "jumps": fields.whole(row["jumps"], fields.JUMPS, "jumps", path, line),
        "duration_min": fields.number(row["duration_min"], fields.DURATION_MIN, "duration_min", path, line),
        "sheet_charged_mah": fields.number(charged, fields.CHARGED_MAH, "charged_mah", path, line)
        if charged else None,
        "charger_log": row.get("charger_log", "") or None,
        "pot_log": row.get("pot_log", "") or None,
        "rail_ok": to_bool(row.get("rail_ok", ""), "rail_ok", path, line),
        "oiled": to_bool(row.get("oiled", ""), "oiled", path, line),
        "notes": row.get("notes", "") or None,
    }
    rec["unplanned"] = (rec["notes"] or "").lower().startswith("unplanned:")
    for c in CONDITION_COLUMNS:
        value = row.get(c, "")
        if c in _CONDITION_RANGES:
            rec[f"sheet_{c}"] = fields.number(value, _CONDITION_RANGES[c], c, path, line) if value else None
        else:
            rec[f"sheet_{c}"] = value or None
    return rec
