"""iCharger / LogView "OpenFormat" charger log reader (raw-formats section 2).

Records `$ch;mode;time_ms;chem;flag;current_10mA;vin_mV;vbat_mV;capacity_mAh;int_t;ext_t;cells...;xor`,
checksum verified; mode-128/130 records are kept as records but never read for capacity; the mAh
put back is the capacity at the end of the last charge phase minus where that phase began (0 when it
opens the run). Every good record is returned in `ChargeLog.records` (one row per record, line order).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pyarrow as pa

CHARGE, DISCHARGE, MONITOR, WAIT, FINISHED, ERROR = 1, 2, 3, 4, 6, 7
SKIPPED_MODES = (128, 130)
BASE_FIELDS = 12
INT32_LIMIT = 2**31
RECORD_COLUMNS = ("line_no", "run", "channel", "mode", "time_s", "current_a", "input_v", "battery_v",
                  "capacity_mah", "int_temp_c", "ext_temp_c", "cell_mv", "raw_fields")
_INT_COLUMNS = ("channel", "mode")
_LIST_COLUMNS = ("cell_mv", "raw_fields")
INT_LIST = pa.list_(pa.int32())


def int_lists(lengths: np.ndarray, values: np.ndarray, valid: np.ndarray) -> pa.ListArray:
    """Integer lists from their lengths and concatenated values (rows not valid are null)."""
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(np.asarray(values, dtype=np.int32)),
                                    type=INT_LIST, mask=pa.array(~np.asarray(valid, dtype=bool)))


def records_frame(line_no: np.ndarray, run: np.ndarray, **columns) -> pd.DataFrame:
    """Records in RECORD_COLUMNS order; a column not given is all missing (NaN or <NA>).
    List columns are Arrow-backed (`int_lists`), so they reach the warehouse without a per-row copy."""
    n = len(line_no)
    data = {"line_no": np.asarray(line_no, dtype=np.int64), "run": np.asarray(run, dtype=np.int32)}
    for name in RECORD_COLUMNS[2:]:
        value = columns.pop(name, None)
        if name in _INT_COLUMNS:
            data[name] = pd.array([pd.NA] * n if value is None else value, dtype="Int32")
        elif name in _LIST_COLUMNS:
            arr = pa.nulls(n, INT_LIST) if value is None else pa.array(value, INT_LIST)
            data[name] = pd.arrays.ArrowExtensionArray(arr)
        else:
            data[name] = np.full(n, np.nan) if value is None else np.asarray(value, dtype=np.float64)
    if columns:
        raise TypeError(f"unknown record columns {sorted(columns)}")
    return pd.DataFrame(data)


@dataclass(frozen=True)
class ChargeRun:
    """One run (the time restarts at 0 for the next run in a concatenated file)."""

    index: int
    first_line: int
    last_line: int
    n_records: int
    n_charge_phases: int
    charge_start_mah: float | None
    charge_end_mah: float | None
    end_voltage_v: float | None
    final_mah: float

    @property
    def charged_mah(self) -> float | None:
        if self.charge_end_mah is None or self.charge_start_mah is None:
            return None
        return self.charge_end_mah - self.charge_start_mah


@dataclass(frozen=True)
class ChargeLog:
    """A parsed charger log (either OpenFormat text or a LogView CSV export)."""

    format: str
    model: str | None
    channel: int | None
    cell_slots: int | None
    lines_total: int
    n_records: int
    n_skipped_records: int
    runs: tuple[ChargeRun, ...]
    damaged: tuple[tuple[int, str, str], ...] = field(default=())
    records: pd.DataFrame | None = field(default=None, compare=False, repr=False)

    @property
    def lines_damaged(self) -> int:
        return len(self.damaged)

    @property
    def n_charge_phases(self) -> int:
        return sum(r.n_charge_phases for r in self.runs)

    @property
    def charged_mah(self) -> float | None:
        """Charge of the single run; None when there is no charge phase or several runs."""
        if len(self.runs) != 1:
            return None
        return self.runs[0].charged_mah

    @property
    def end_voltage_v(self) -> float | None:
        return self.runs[-1].end_voltage_v if len(self.runs) == 1 else None

    @property
    def charge_status(self) -> str:
        if not self.runs:
            return "no_records"
        if len(self.runs) > 1:
            return "multiple_runs"
        return "ok" if self.runs[0].charged_mah is not None else "no_charge_phase"

    def charge_for_experiment(self, path: object) -> float:
        """The mAh for an experiment's charge, or an error naming the file (and runs)."""
        from hopstudy.errors import HopstudyError

        if not self.runs:
            raise HopstudyError(f"{path}: charger log has no records")
        if len(self.runs) > 1:
            spans = ", ".join(f"run {r.index} lines {r.first_line}-{r.last_line}" for r in self.runs)
            raise HopstudyError(f"{path}: charger log holds {len(self.runs)} runs ({spans}); one run per experiment")
        charged = self.runs[0].charged_mah
        if charged is None:
            raise HopstudyError(
                f"{path}: charger log has no charge phase (mode 1); a discharge log is not an experiment's charge"
            )
        from hopstudy.ingest import fields

        return fields.check(charged, fields.CHARGED_MAH, "charged mAh", path, None)

    def summary(self) -> dict:
        run = self.runs[0] if len(self.runs) == 1 else None
        return {
            "format": self.format, "model": self.model, "channel": self.channel, "cell_slots": self.cell_slots,
            "n_records": self.n_records, "n_runs": len(self.runs), "n_charge_phases": self.n_charge_phases,
            "charge_start_mah": run.charge_start_mah if run else None,
            "charge_end_mah": run.charge_end_mah if run else None,
            "charged_mah": self.charged_mah, "end_voltage_v": self.end_voltage_v,
            "charge_status": self.charge_status,
        }


def checksum(body: bytes) -> int:
    """XOR of every byte from `$` through the last `;`."""
    x = 0
    for b in body:
        x ^= b
    return x


class _RunBuilder:
    def __init__(self, index: int, first_line: int):
        self.index = index
        self.first_line = first_line
        self.last_line = first_line
        self.n_records = 0
        self.phases = 0
        self.prev_mode: int | None = None
        self.prev_capacity = 0.0
        self.start: float | None = None
        self.end: float | None = None
        self.end_v: float | None = None

    def add(self, line_no: int, mode: int, capacity: float, vbat_v: float) -> None:
        if mode == CHARGE:
            if self.prev_mode != CHARGE:
                self.phases += 1
                self.start = self.prev_capacity if self.prev_mode is not None else 0.0
            self.end = capacity
            self.end_v = vbat_v
        self.prev_mode = mode
        self.prev_capacity = capacity
        self.n_records += 1
        self.last_line = line_no

    def build(self) -> ChargeRun:
        return ChargeRun(self.index, self.first_line, self.last_line, self.n_records, self.phases,
                         self.start, self.end, self.end_v, self.prev_capacity)


def _split_lines(data: bytes) -> list[bytes]:
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    return lines


def read_icharger(data: bytes, path: object = "<charger log>") -> ChargeLog:
    """Parse an OpenFormat log; damaged records (bad checksum, bad fields) are skipped and counted."""
    lines = _split_lines(data)
    model = None
    channel = None
    cell_slots = None
    damaged: list[tuple[int, str, str]] = []
    runs: list[ChargeRun] = []
    run: _RunBuilder | None = None
    prev_time = -1
    n_records = 0
    skipped = 0
    good: list[list[int]] = []
    good_at: list[tuple[int, int]] = []
    other: list[list[int]] = []
    other_at: list[tuple[int, int]] = []
    for idx, raw in enumerate(lines):
        line_no = idx + 1
        text = raw.rstrip(b"\r")
        if not text.strip():
            continue
        if text.startswith(b"@"):
            if idx == 0 or (model is None and n_records == 0):
                model = text.replace(b"\x00", b"").decode("ascii", "replace").split(";")[0].partition(":")[2].strip()
                continue
            damaged.append((line_no, "header line among the records", _excerpt(text)))
            continue
        reason = None
        if not text.startswith(b"$"):
            reason = "not a charger record"
        else:
            cut = text.rfind(b";")
            try:
                expected = int(text[cut + 1:].strip()) if cut > 0 else None
            except ValueError:
                expected = None
            if expected is None:
                reason = "checksum field is not a number"
            elif checksum(text[:cut + 1]) != expected:
                reason = "checksum does not match"
            else:
                try:
                    values = [int(v) for v in text[1:cut].split(b";")]
                except ValueError:
                    reason = "a field that is not a number"
                else:
                    if len(values) < 3:
                        reason = f"{len(values) + 1} fields; a record needs channel, mode and time"
                    elif min(values) <= -INT32_LIMIT or max(values) >= INT32_LIMIT:
                        reason = "a field out of range"
        if reason is not None:
            damaged.append((line_no, reason, _excerpt(text)))
            continue
        ch, mode = values[0], values[1]
        if channel is None:
            channel = ch
        elif ch != channel:
            damaged.append((line_no, f"record for channel {ch} in a channel {channel} log", _excerpt(text)))
            continue
        if mode in SKIPPED_MODES:
            skipped += 1
            other.append(values)
            other_at.append((line_no, run.index if run is not None else len(runs) + 1))
            continue
        n_fields = len(values) + 1
        if n_fields <= BASE_FIELDS:
            damaged.append((line_no, f"{n_fields} fields; a record needs more than {BASE_FIELDS}", _excerpt(text)))
            continue
        if cell_slots is None:
            cell_slots = n_fields - BASE_FIELDS
        elif n_fields - BASE_FIELDS != cell_slots:
            damaged.append((line_no, f"{n_fields - BASE_FIELDS} cell fields, the log has {cell_slots}",
                            _excerpt(text)))
            continue
        time_ms = values[2]
        if run is None or time_ms < prev_time:
            if run is not None:
                runs.append(run.build())
            run = _RunBuilder(len(runs) + 1, line_no)
        prev_time = time_ms
        run.add(line_no, mode, float(values[8]), values[7] / 1000.0)
        n_records += 1
        good.append(values)
        good_at.append((line_no, run.index))
    if run is not None:
        runs.append(run.build())
    return ChargeLog("icharger", model, channel, cell_slots, len(lines), n_records, skipped, tuple(runs),
                     tuple(damaged), _records(good, good_at, other, other_at))


def _records(good: list[list[int]], good_at: list[tuple[int, int]], other: list[list[int]],
             other_at: list[tuple[int, int]]) -> pd.DataFrame:
    """Measurement records scaled to units; mode-128/130 records keep only channel, mode, time and
    their remaining fields as written (`raw_fields`), never a capacity."""
    n, m = len(good), len(other)
    width = len(good[0]) if n else BASE_FIELDS
    g = np.array(good, dtype=np.int64).reshape(n, width)
    at = np.array(good_at + other_at, dtype=np.int64).reshape(n + m, 2)
    head = np.array([v[:3] for v in other], dtype=np.int64).reshape(m, 3)
    order = np.argsort(at[:, 0], kind="stable")
    pad = np.full(m, np.nan)
    is_good = order < n
    rest_len = np.concatenate([np.zeros(n, np.int64), [len(v) - 3 for v in other]])[order]
    rest = [x for v in other for x in v[3:]]

    def scaled(col: int, unit: float) -> np.ndarray:
        return np.concatenate([g[:, col] / unit, pad])[order]

    return records_frame(
        at[order, 0], at[order, 1],
        channel=np.concatenate([g[:, 0], head[:, 0]])[order],
        mode=np.concatenate([g[:, 1], head[:, 1]])[order],
        time_s=np.concatenate([g[:, 2], head[:, 2]])[order] / 1000.0,
        current_a=scaled(5, 100.0), input_v=scaled(6, 1000.0), battery_v=scaled(7, 1000.0),
        capacity_mah=scaled(8, 1.0), int_temp_c=scaled(9, 10.0), ext_temp_c=scaled(10, 10.0),
        cell_mv=int_lists(np.where(is_good, width - BASE_FIELDS + 1, 0), g[:, BASE_FIELDS - 1:].ravel(), is_good),
        raw_fields=int_lists(rest_len, rest, ~is_good),
    )


def _excerpt(raw: bytes) -> str:
    return raw[:80].decode("ascii", "backslashreplace")
