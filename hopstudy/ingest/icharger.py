"""iCharger / LogView "OpenFormat" charger log reader (raw-formats section 2).

Records `$ch;mode;time_ms;chem;flag;current_10mA;vin_mV;vbat_mV;capacity_mAh;int_t;ext_t;cells...;xor`,
checksum verified; mode-128/130 records are kept as records but never read for capacity. A run is
split into phases by mode; the charger restarts its counter at 0 when a phase starts and the first
record of a phase may still carry the previous phase's final count, so each phase is measured from
where its counter restarted. The mAh put back is the end of the last charge phase minus that start;
it is cross-checked against the current integrated over the same span (`check_charge`). Every good
record is returned in `ChargeLog.records` (one row per record, line order).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property
from itertools import pairwise
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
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
    import pandas as pd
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


# The physical cross-check: a charge whose counter and integrated current disagree by more than
# CHECK_TOLERANCE_MAH or CHECK_TOLERANCE_FRACTION of the charge (whichever is larger) is flagged, and so is
# one below NEAR_ZERO_MAH (an aborted start: the protocol's recharges are hundreds of mAh).
CHECK_TOLERANCE_MAH = 20.0
CHECK_TOLERANCE_FRACTION = 0.03
NEAR_ZERO_MAH = 20.0
RESTART_SEARCH_RECORDS = 5
DISCHARGE_WORDS = ("entladen", "entladung", "discharge")
MODE_NAMES = {CHARGE: "charge", DISCHARGE: "discharge", MONITOR: "monitor", WAIT: "wait", FINISHED: "finished",
              ERROR: "error"}


@dataclass(frozen=True)
class ChargePhase:
    """Consecutive records of one mode. The counter is measured from `start_line` (where it restarted,
    past a stale first record) to `last_line`; `integrated_mah` is the current over that same span."""

    index: int
    mode: int | None
    kind: str
    first_line: int
    last_line: int
    start_line: int
    n_records: int
    start_time_s: float
    end_time_s: float
    first_count_mah: float
    start_mah: float
    end_mah: float
    integrated_mah: float | None
    restarted: bool
    end_voltage_v: float | None
    counter_drop: tuple[int, float, float] | None = None

    @property
    def counted_mah(self) -> float:
        return self.end_mah - self.start_mah


@dataclass(frozen=True)
class ChargeRun:
    """One run (the time restarts at 0 for the next run in a concatenated file) and its phases."""

    index: int
    first_line: int
    last_line: int
    n_records: int
    phases: tuple[ChargePhase, ...]
    final_mah: float

    @property
    def charge_phases(self) -> tuple[ChargePhase, ...]:
        return tuple(p for p in self.phases if p.kind == "charge")

    @property
    def n_charge_phases(self) -> int:
        return len(self.charge_phases)

    @property
    def last_charge(self) -> ChargePhase | None:
        charges = self.charge_phases
        return charges[-1] if charges else None

    @property
    def charge_start_mah(self) -> float | None:
        return self.last_charge.start_mah if self.last_charge else None

    @property
    def charge_end_mah(self) -> float | None:
        return self.last_charge.end_mah if self.last_charge else None

    @property
    def end_voltage_v(self) -> float | None:
        return self.last_charge.end_voltage_v if self.last_charge else None

    @property
    def charged_mah(self) -> float | None:
        """End of the last charge phase minus where its counter started (after its restart)."""
        return self.last_charge.counted_mah if self.last_charge else None


@dataclass(frozen=True)
class ChargeCheck:
    """The physical cross-check of one charge: counter against integrated current, and why it is flagged."""

    counter_mah: float
    integrated_mah: float | None
    reasons: tuple[str, ...]

    @property
    def flag_reason(self) -> str | None:
        return "; ".join(self.reasons) if self.reasons else None


def _mah(x: float) -> str:
    return f"{x:.0f}" if abs(x - round(x)) < 1e-9 else f"{x:.1f}"


def check_charge(run: ChargeRun, torn_end: int | None = None) -> ChargeCheck | None:
    """Counter against integrated current for the run's charge (None without a charge phase): flagged when
    they disagree, when the charge is zero or near zero, when the counter drops inside the counted span,
    when an earlier charge phase (not followed by a discharge) is left out of the count, or when the log
    ends in a torn record after the run (`torn_end`: the recording stopped while the charger was sending,
    so the charge may be cut short)."""
    last = run.last_charge
    if last is None:
        return None
    counter = last.counted_mah
    integral = last.integrated_mah
    reasons = []
    if counter < NEAR_ZERO_MAH:
        span = last.end_time_s - last.start_time_s
        reasons.append(f"{'zero' if counter <= 0 else 'near-zero'} charge: {_mah(counter)} mAh in {span:.0f} s"
                       " (an aborted charge?)")
    if integral is not None:
        diff = counter - integral
        allowed = max(CHECK_TOLERANCE_MAH, CHECK_TOLERANCE_FRACTION * max(abs(counter), abs(integral)))
        if abs(diff) > allowed:
            base = max(abs(counter), abs(integral))
            reasons.append(f"counter {_mah(counter)} mAh and integrated current {integral:.1f} mAh disagree by"
                           f" {abs(diff):.1f} mAh ({100 * abs(diff) / base:.1f} %)")
    if last.counter_drop is not None:
        line, before, after = last.counter_drop
        reasons.append(f"the counter drops from {_mah(before)} to {_mah(after)} mAh at line {line}")
    for earlier in run.charge_phases[:-1]:
        later = [p for p in run.phases if p.index > earlier.index and p.index < last.index]
        if earlier.counted_mah > CHECK_TOLERANCE_MAH and not any(p.kind == "discharge" for p in later):
            reasons.append(f"an earlier charge phase (lines {earlier.first_line}-{earlier.last_line},"
                           f" {_mah(earlier.counted_mah)} mAh) is not counted")
    if torn_end is not None and torn_end > run.last_line:
        reasons.append(f"the log ends in a torn record (line {torn_end}, no line end): the recording may have"
                       " stopped before the charge finished")
    return ChargeCheck(counter, integral, tuple(reasons))


def torn_end_line(data: bytes, n_lines: int, damaged: list[tuple[int, str, str]]) -> int | None:
    """The last line's number when it is a torn record: the file does not end with a line end and that
    line is damaged (a complete last record without a line end is not torn)."""
    if data and not data.endswith((b"\n", b"\r")) and damaged and damaged[-1][0] == n_lines:
        return n_lines
    return None


def discharge_in_name(path: object) -> str | None:
    """The discharge word in a file's name (not its folders), if any."""
    name = str(path).replace("\\", "/").rsplit("/", 1)[-1].lower()
    return next((f"the file name says {w!r}" for w in DISCHARGE_WORDS if w in name), None)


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
    discharge_evidence: str | None = None
    torn_end: int | None = None  # the line of a torn last record (`torn_end_line`)

    @property
    def lines_damaged(self) -> int:
        return len(self.damaged)

    @property
    def n_charge_phases(self) -> int:
        return sum(r.n_charge_phases for r in self.runs)

    @property
    def charged_mah(self) -> float | None:
        """Charge of the single run; None when there is no charge phase, several runs or a discharge export."""
        if len(self.runs) != 1 or self.discharge_evidence:
            return None
        return self.runs[0].charged_mah

    @property
    def end_voltage_v(self) -> float | None:
        return self.runs[-1].end_voltage_v if len(self.runs) == 1 else None

    @property
    def check(self) -> ChargeCheck | None:
        """The cross-check of the charge this log gives (None when it gives none)."""
        return check_charge(self.runs[0], self.torn_end) if self.charged_mah is not None else None

    @property
    def charge_status(self) -> str:
        if not self.runs:
            return "no_records"
        if self.discharge_evidence:
            return "discharge"
        if len(self.runs) > 1:
            return "multiple_runs"
        return "ok" if self.runs[0].charged_mah is not None else "no_charge_phase"

    def charge_for_experiment(self, path: object) -> float:
        """The mAh for an experiment's charge, or an error naming the file (and runs, or the evidence)."""
        from hopstudy.errors import HopstudyError

        if not self.runs:
            raise HopstudyError(f"{path}: {self._no_records_reason()}")
        if self.discharge_evidence:
            raise HopstudyError(f"{path}: a discharge log, not a charge ({self.discharge_evidence});"
                                " never counted as charged mAh")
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

    def _no_records_reason(self) -> str:
        if not self.damaged:
            return "charger log has no records"
        line, reason, excerpt = self.damaged[0]
        return (f"none of its {len(self.damaged)} record lines is a good charger record (line {line}: {reason}:"
                f" {excerpt[:40]!r}); not a charger log this reader knows")

    def summary(self) -> dict:
        run = self.runs[0] if len(self.runs) == 1 else None
        check = self.check
        return {
            "format": self.format, "model": self.model, "channel": self.channel, "cell_slots": self.cell_slots,
            "n_records": self.n_records, "n_runs": len(self.runs), "n_charge_phases": self.n_charge_phases,
            "charge_start_mah": run.charge_start_mah if run else None,
            "charge_end_mah": run.charge_end_mah if run else None,
            "charged_mah": self.charged_mah, "end_voltage_v": self.end_voltage_v,
            "charge_status": self.charge_status,
            "counter_mah": check.counter_mah if check else None,
            "integrated_mah": check.integrated_mah if check else None,
            "flag_reason": check.flag_reason if check else None,
            "discharge_evidence": self.discharge_evidence,
        }

    @cached_property
    def phases_table(self) -> pa.Table:
        """One row per phase of every run (what `charge_phases` stores), as Arrow in PHASE_SCHEMA (NaN and
        None both missing)."""
        rows = [(r.index, p.index, p.mode, p.kind, p.first_line, p.last_line, p.start_line, p.n_records,
                 p.start_time_s, p.end_time_s, p.first_count_mah, p.start_mah, p.end_mah, p.integrated_mah,
                 p.restarted, p.end_voltage_v)
                for r in self.runs for p in r.phases]
        columns = list(zip(*rows)) or [()] * len(PHASE_SCHEMA)
        return pa.table([pa.array(c, f.type, from_pandas=True) for c, f in zip(columns, PHASE_SCHEMA)],
                        schema=PHASE_SCHEMA)

    @cached_property
    def records_table(self) -> pa.Table | None:
        """`records` as Arrow in RECORD_SCHEMA (None without records)."""
        if self.records is None or self.records.empty:
            return None
        return pa.Table.from_pandas(self.records[RECORD_SCHEMA.names], schema=RECORD_SCHEMA,
                                    preserve_index=False).replace_schema_metadata(None)


_PLAIN_INTS = re.compile(rb"-?[0-9]+(?:;-?[0-9]+)*")  # int() would also take "1_000", " 12" or "+5"

PHASE_SCHEMA = pa.schema([
    ("run", pa.int32()), ("phase", pa.int32()), ("mode", pa.int32()), ("kind", pa.string()),
    ("first_line", pa.int32()), ("last_line", pa.int32()), ("start_line", pa.int32()), ("n_records", pa.int32()),
    ("start_time_s", pa.float64()), ("end_time_s", pa.float64()), ("first_count_mah", pa.float64()),
    ("start_mah", pa.float64()), ("end_mah", pa.float64()), ("integrated_mah", pa.float64()),
    ("restarted", pa.bool_()), ("end_voltage_v", pa.float64()),
])
RECORD_SCHEMA = pa.schema([
    ("line_no", pa.int32()), ("run", pa.int32()), ("channel", pa.int32()), ("mode", pa.int32()),
    ("time_s", pa.float64()), ("current_a", pa.float64()), ("input_v", pa.float64()), ("battery_v", pa.float64()),
    ("capacity_mah", pa.float64()), ("int_temp_c", pa.float64()), ("ext_temp_c", pa.float64()),
    ("cell_mv", INT_LIST), ("raw_fields", INT_LIST),
])


def integrate_mah(time_s: np.ndarray, current_a: np.ndarray) -> float | None:
    """Current integrated over the record intervals (trapezoids), in mAh; None where it cannot be."""
    t = np.asarray(time_s, dtype=float)
    i = np.asarray(current_a, dtype=float)
    if t.size < 2 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(i))):
        return None if t.size >= 2 else 0.0
    return float(np.sum((i[1:] + i[:-1]) * np.diff(t)) / 2.0 / 3.6)


def _restart(cap: np.ndarray, current: np.ndarray, time_s: np.ndarray, before: tuple[float, float, float] | None
             ) -> int | None:
    """Where the counter restarted at 0 within a phase's first records: the first record near 0 that
    opens the phase, follows stale copies of the last phase's final count, or is reached by a jump the
    current cannot explain. `before` is (count, current, time) of the record that precedes the phase,
    None at a run's start (the run's first phase counts from 0)."""
    if before is None:
        return 0
    for k in range(min(RESTART_SEARCH_RECORDS, cap.size)):
        prev_cap, prev_i, prev_t = before if k == 0 else (cap[k - 1], current[k - 1], time_s[k - 1])
        dt = max(time_s[k] - prev_t, 0.0)
        reach = 2.0 + 2.0 * max(abs(prev_i), abs(current[k])) * dt / 3.6
        if abs(cap[k]) > reach:
            continue
        if k == 0 or bool(np.all(cap[:k] == before[0])) or abs(cap[k] - prev_cap) > reach:
            return k
    return None


def _counter_drop(line_no: np.ndarray, cap: np.ndarray, current: np.ndarray, time_s: np.ndarray
                  ) -> tuple[int, float, float] | None:
    """The first fall of the counter against the current's sign that the current cannot explain."""
    if cap.size < 2:
        return None
    step = np.diff(cap)
    reach = 2.0 + 2.0 * np.maximum(np.abs(current[1:]), np.abs(current[:-1])) * np.diff(time_s) / 3.6
    finite = current[np.isfinite(current)]
    sign = (np.sign(finite.mean()) if finite.size else 0.0) or 1.0
    bad = np.flatnonzero(sign * step < -reach)
    if bad.size == 0:
        return None
    k = int(bad[0])
    return int(line_no[k + 1]), float(cap[k]), float(cap[k + 1])


def build_phases(line_no: np.ndarray, mode: np.ndarray | None, time_s: np.ndarray, current_a: np.ndarray,
                 battery_v: np.ndarray, cap: np.ndarray, kind: str = "charge") -> tuple[ChargePhase, ...]:
    """Split one run's measurement records into phases by mode and find where each phase's counter
    restarted. `mode` None means one phase of `kind` (a LogView export has no mode)."""
    n = len(line_no)
    if n == 0:
        return ()
    modes = np.zeros(n, dtype=np.int64) if mode is None else np.asarray(mode, dtype=np.int64)
    cuts = np.flatnonzero(np.diff(modes) != 0) + 1
    bounds = np.concatenate([[0], cuts, [n]])
    out = []
    for idx, (a, b) in enumerate(pairwise(bounds), start=1):
        c, i, t = cap[a:b], current_a[a:b], time_s[a:b]
        before = None if a == 0 else (float(cap[a - 1]), float(current_a[a - 1]), float(time_s[a - 1]))
        k = _restart(c, i, t, before)
        restarted = k is not None and a > 0
        start_mah = 0.0 if k is not None else float(c[0])
        k = k or 0
        v = battery_v[b - 1]
        phase_mode = None if mode is None else int(modes[a])
        phase_kind = kind if phase_mode is None else MODE_NAMES.get(phase_mode, f"mode {phase_mode}")
        out.append(ChargePhase(
            idx, phase_mode, phase_kind, int(line_no[a]), int(line_no[b - 1]), int(line_no[a + k]),
            int(b - a), float(t[0]), float(t[-1]), float(c[0]), start_mah, float(c[-1]),
            integrate_mah(t[k:], i[k:]), restarted, None if not np.isfinite(v) else float(v),
            _counter_drop(line_no[a + k:b], c[k:], i[k:], t[k:])))
    return tuple(out)


def checksum(body: bytes) -> int:
    """XOR of every byte from `$` through the last `;`."""
    x = 0
    for b in body:
        x ^= b
    return x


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
    run_index = 0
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
                record = text[1:cut]
                if not _PLAIN_INTS.fullmatch(record):
                    reason = "a field that is not a plain integer"
                else:
                    values = [int(v) for v in record.split(b";")]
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
            other_at.append((line_no, max(run_index, 1)))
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
        if run_index == 0 or time_ms < prev_time:
            run_index += 1
        prev_time = time_ms
        n_records += 1
        good.append(values)
        good_at.append((line_no, run_index))
    return ChargeLog("icharger", model, channel, cell_slots, len(lines), n_records, skipped,
                     _runs(good, good_at), tuple(damaged), _records(good, good_at, other, other_at),
                     discharge_in_name(path), torn_end_line(data, len(lines), damaged))


def _runs(good: list[list[int]], good_at: list[tuple[int, int]]) -> tuple[ChargeRun, ...]:
    """The runs of the measurement records, each split into phases."""
    if not good:
        return ()
    g = np.array([v[:9] for v in good], dtype=np.int64)
    at = np.array(good_at, dtype=np.int64)
    out = []
    for r in np.unique(at[:, 1]):
        sel = at[:, 1] == r
        lines, rec = at[sel, 0], g[sel]
        phases = build_phases(lines, rec[:, 1], rec[:, 2] / 1000.0, rec[:, 5] / 100.0, rec[:, 7] / 1000.0,
                              rec[:, 8].astype(float))
        out.append(ChargeRun(int(r), int(lines[0]), int(lines[-1]), int(sel.sum()), phases, float(rec[-1, 8])))
    return tuple(out)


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
