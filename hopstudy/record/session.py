"""`record pot` and `record charger` as stage functions: the plan and the rig in, a raw file and a
one-line account of it out."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console

from hopstudy.record.bench import BenchPlan
from hopstudy.record.rig import Rig
from hopstudy.record.serial_loop import Ended, record_stream

MARGIN_MIN = 3.0


def default_max_minutes(plan: BenchPlan) -> float:
    """The protocol's duration plus a margin for the setup before the first drop."""
    return plan.duration_min + MARGIN_MIN


@dataclass(frozen=True)
class PotRecording:
    path: Path
    ended: Ended
    lines: int
    damaged_lines: int
    dropped_packets: int
    reboots: int
    jumps_found: int
    expected_jumps: int

    def summary(self) -> str:
        return (f"{self.path}: {self.lines:,} lines ({self.damaged_lines} damaged), {self.dropped_packets} dropped"
                f" packets, {self.reboots} reboots, {self.jumps_found} jumps found ({self.expected_jumps}"
                f" expected); {self.ended.detail} after {self.ended.elapsed_s:.0f} s")


@dataclass(frozen=True)
class ChargerRecording:
    path: Path
    ended: Ended
    records: int
    damaged: int
    charged_mah: float | None

    def summary(self) -> str:
        mah = f"{self.charged_mah:.0f} mAh charged" if self.charged_mah is not None else "no charge phase"
        return (f"{self.path}: {self.records:,} records ({self.damaged} damaged), {mah}; {self.ended.detail}"
                f" after {self.ended.elapsed_s:.0f} s")


def started_now() -> str:
    return dt.datetime.now().astimezone().isoformat(timespec="seconds")


def record_pot(plan: BenchPlan, rig: Rig, port: str, out: Path, *, baud: int = 115200, jumps: int | None = None,
               max_minutes: float | None = None, stop_at_jumps: bool = True,
               console: Console | None = None) -> PotRecording:
    """Record the string pot of `plan`'s experiment from `port` into `out` (see `serial_loop`)."""
    from hopstudy.record.potstream import PotStream
    from hopstudy.record.view import PotView

    expected = plan.jumps if jumps is None else jumps
    max_s = 60.0 * (max_minutes if max_minutes is not None else default_max_minutes(plan))
    stream = PotStream(plan.experiment_id, started_now(), rig, plan.start_mark_m,
                       expected if stop_at_jumps else 10**9)
    view = PotView(console or Console(), stream, port, str(out), max_s, 60.0 * plan.duration_min)
    try:
        ended = record_stream(stream, port, baud, out, max_s=max_s, view=view)
    finally:
        view.close()
    live = stream.live
    return PotRecording(out, ended, live.lines, live.damaged_lines, live.dropped_packets, live.reboots,
                        live.jumps_found, expected)


def record_charger(plan: BenchPlan, port: str, out: Path, *, baud: int = 115200, max_minutes: float = 180.0,
                   idle_s: float = 10.0, console: Console | None = None) -> ChargerRecording:
    """Record a charger's USB stream from `port` into `out` until the charge finishes."""
    from hopstudy.record.chargerstream import ChargerStream
    from hopstudy.record.view import ChargerView

    stream = ChargerStream(idle_s=idle_s)
    max_s = 60.0 * max_minutes
    view = ChargerView(console or Console(), stream, plan.experiment_id, port, str(out), max_s)
    try:
        ended = record_stream(stream, port, baud, out, max_s=max_s, view=view, analyse_every_s=0.2)
    finally:
        view.close()
    live = stream.live
    return ChargerRecording(out, ended, live.records, live.damaged, live.charged_mah)


def _csv_line(values: list[str]) -> str:
    import csv
    import io

    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


def append_sheet_row(sheet: Path, plan: BenchPlan, charger_log: Path | None, pot_log: Path | None) -> str:
    """Put the recorded log paths (relative to the sheet) into the day's sheet: a new row (id, date, paths;
    what the experimenter types left empty) appended, or, when the sheet already has the experiment's row
    (the plan's run-sheet CSV has one per slot), its empty `charger_log` / `pot_log` cells filled in place,
    every other byte kept. A missing sheet is made with the sheet's columns; a row whose paths are already
    filled with other files is an error (nothing is overwritten)."""
    import os

    from hopstudy.errors import HopstudyError
    from hopstudy.ingest.sheet import read_table

    def relative(path: Path | None) -> str:
        return "" if path is None else os.path.relpath(path.resolve(), sheet.resolve().parent)

    paths = {"charger_log": relative(charger_log), "pot_log": relative(pot_log)}
    if not sheet.exists():
        columns = ["experiment_id", "date", "charged_mah", "charger_log", "pot_log", "starts", "jumps",
                   "duration_min", "rail_ok", "oiled", "notes"]
        row = _csv_line([{"experiment_id": plan.experiment_id, "date": plan.date, **paths}.get(c, "")
                         for c in columns])
        sheet.parent.mkdir(parents=True, exist_ok=True)
        sheet.write_text(_csv_line(columns) + row, encoding="utf-8")
        return row.strip()
    data = sheet.read_bytes()
    table = read_table(data, sheet)
    columns = list(table.columns)
    missing = [c for c in ("experiment_id", "date", "charger_log", "pot_log") if c not in columns]
    if missing:
        raise HopstudyError(f"{sheet}: has no column {', '.join(missing)} for the recorded logs")
    existing = [(line, row) for line, row in table.rows if row.get("experiment_id") == plan.experiment_id]
    if not existing:
        row = _csv_line([{"experiment_id": plan.experiment_id, "date": plan.date, **paths}.get(c, "")
                         for c in columns])
        with open(sheet, "ab") as f:
            f.write((b"" if data.endswith(b"\n") else b"\n") + row.encode("utf-8"))
        return row.strip()
    line_no, row = existing[0]
    clash = [f"{k} is {row[k]!r}" for k, v in paths.items() if v and row.get(k, "").strip() not in ("", v)]
    if clash:
        raise HopstudyError(f"{sheet}:{line_no}: the row of {plan.experiment_id} already names other logs"
                            f" ({'; '.join(clash)}); nothing changed")
    filled = {**row, **{k: v for k, v in paths.items() if v}}
    if not filled.get("date", "").strip():
        filled["date"] = plan.date
    lines = data.decode("utf-8-sig" if data.startswith(b"\xef\xbb\xbf") else "utf-8").split("\n")
    ending = "\r" if lines[line_no - 1].endswith("\r") else ""
    lines[line_no - 1] = _csv_line([filled.get(c, "") for c in columns]).rstrip("\n") + ending
    text = ("\ufeff" if data.startswith(b"\xef\xbb\xbf") else "") + "\n".join(lines)
    tmp = sheet.with_name(sheet.name + ".tmp")
    tmp.write_bytes(text.encode("utf-8"))
    os.replace(tmp, sheet)
    return lines[line_no - 1].strip()
