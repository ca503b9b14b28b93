"""Passive-draw calibration CSV reader (raw-formats section 4).

Columns `date,duration_min,charged_mah` (+ optional `charger_log`, `notes`); a bad row is an error, and
every bad row is listed at once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

from hopstudy.errors import HopstudyError, RowErrors
from hopstudy.ingest import fields
from hopstudy.ingest.sheet import read_table, to_date

PASSIVE_REQUIRED = ("date", "duration_min")


def read_passive(data: bytes, path: object = "<passive>") -> tuple[pd.DataFrame, int]:
    """Calibration points: date, duration_min, charged_mah (or a charger_log to read it from). Every bad
    row is an error naming its line, all raised together."""
    import pandas as pd
    bad = RowErrors()
    table = read_table(data, path, bad)
    missing = [c for c in PASSIVE_REQUIRED if c not in table.columns]
    if missing:
        raise HopstudyError(f"{path}:1: passive-draw calibration header lacks column(s) {', '.join(missing)}")
    if "charged_mah" not in table.columns and "charger_log" not in table.columns:
        raise HopstudyError(f"{path}:1: passive-draw calibration needs a charged_mah or charger_log column")
    out = []
    for line, row in table.rows:
        with bad.row(line):
            out.append(_point(row, path, line))
    bad.check()
    return pd.DataFrame(out, columns=["line_no", "date", "duration_min", "charged_mah", "charger_log",
                                      "notes"]), table.lines_total


def _point(row: dict[str, str], path: object, line: int) -> dict:
    charged = row.get("charged_mah", "")
    log = row.get("charger_log", "") or None
    if not charged and not log:
        raise HopstudyError(f"{path}:{line}: neither charged_mah nor charger_log is given")
    return {
        "line_no": line,
        "date": to_date(row["date"], path, line),
        "duration_min": fields.number(row["duration_min"], fields.DURATION_MIN, "duration_min", path, line),
        "charged_mah": fields.number(charged, fields.CHARGED_MAH, "charged_mah", path, line) if charged else None,
        "charger_log": log,
        "notes": row.get("notes", "") or None,
    }
