"""The ingest stage: raw files in, warehouse rows out, one transaction per file.

Each file is read, hashed and parsed before anything is written; a parse error names the file,
line and reason and writes nothing. Same bytes under the same path change nothing; changed bytes
are a new version, and what derived from the old version is marked stale (never deleted).
"""

from __future__ import annotations

import difflib
import math
import os
import re
import stat
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from concurrent.futures import Future

    import pandas as pd

    from hopstudy.ingest.icharger import ChargeLog
    from hopstudy.protocol import Protocol

from hopstudy import userfiles
from hopstudy.errors import HopstudyError, RowErrors, WarehouseWriteError
from hopstudy.ingest import fields
from hopstudy.ingest.ahead import ORDER, Raw, ReadAhead, parse_charger, read_raw, stamp
from hopstudy.ingest.detect import check_kind, detect_kind
from hopstudy.ingest.stringpot import REASONS, PotLog, parse_header, read_pot_log
from hopstudy.store import ingest_sql, plan_sql
from hopstudy.store.db import DatabaseError, Warehouse
from hopstudy.store.plan_sql import (
    PLAN_VS_ACTUAL_COLUMNS,
    load_protocol_json,
    plan_protocol_id,
    plan_slots,
    plan_vs_actual_rows,
)


@dataclass(frozen=True)
class FileResult:
    """What happened to one raw file."""

    path: str
    kind: str
    sha256: str
    outcome: str
    version: int
    lines_total: int
    lines_damaged: int
    experiment_id: str | None = None


@dataclass(frozen=True)
class FlaggedCharge:
    """A charger log whose charge failed the physical cross-check, with both numbers, the decision in
    force ('pending' until a person accepts or rejects it) and whether a current sheet row or calibration
    point names it (a log ingested before its sheet is not pending review until one does)."""

    path: str
    sha256: str
    reason: str
    counter_mah: float | None
    integrated_mah: float | None
    decision: str
    in_use: bool = True

    @property
    def pending(self) -> bool:
        return self.in_use and self.decision == "pending"

    def line(self) -> str:
        counter = "-" if self.counter_mah is None else f"{self.counter_mah:g}"
        integral = "-" if self.integrated_mah is None else f"{self.integrated_mah:.1f}"
        state = self.decision if self.in_use else (
            ("no decision yet" if self.decision == "pending" else self.decision)
            + "; not used by any sheet or calibration yet")
        return f"{self.path}: charge flagged ({self.reason}); counter {counter} mAh, integrated {integral} mAh; {state}"


@dataclass(frozen=True)
class Refusal:
    """A file an ingest refused, nothing of it stored, with every reason (one line each)."""

    path: str
    reasons: tuple[str, ...]


@dataclass(frozen=True)
class IngestReport:
    """Files ingested / unchanged / new versions, damage per file, plan deviations (missing, unplanned,
    repeated: planned experiments run more than once), warnings, flagged charges, refused files."""

    files: tuple[FileResult, ...]
    missing_planned: tuple[str, ...]
    unplanned_runs: tuple[str, ...]
    warnings: tuple[str, ...] = field(default=())
    repeated_runs: tuple[str, ...] = field(default=())
    changes: tuple[str, ...] = field(default=())
    flagged_charges: tuple[FlaggedCharge, ...] = field(default=())
    refused: tuple[Refusal, ...] = field(default=())

    def _paths(self, outcome: str) -> tuple[str, ...]:
        return tuple(f.path for f in self.files if f.outcome == outcome)

    @property
    def ingested(self) -> tuple[str, ...]:
        return self._paths("ingested")

    @property
    def unchanged(self) -> tuple[str, ...]:
        return self._paths("unchanged")

    @property
    def new_versions(self) -> tuple[str, ...]:
        return self._paths("new_version")

    @property
    def damaged(self) -> dict[str, int]:
        return {f.path: f.lines_damaged for f in self.files if f.lines_damaged}


@dataclass
class _Context:
    wh: Warehouse
    protocol: Protocol | None
    forced_kind: str | None
    experiment_id: str | None
    done: dict[str, FileResult] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    slots: pd.DataFrame | None = None
    raw_root: Path | None = None
    protocol_given: bool = False  # `protocol` was passed (not the newest plan's, loaded when first needed)
    charge_logs: dict[str, ChargeLog] = field(default_factory=dict)  # parsed in this ingest, by SHA-256
    read_shas: dict[str, tuple[tuple[int, int], str]] = field(default_factory=dict)  # path -> (size, mtime), sha
    known: ingest_sql.KnownFiles | None = None  # what the warehouse holds; None: load again before use
    new_files: ingest_sql.NewFiles | None = None  # rows of a group's new files, written at its end


def _remember(ctx: _Context, raw: Raw) -> None:
    """Keep a file's hash for this ingest (a sheet names the pot logs read just before it)."""
    if raw.stamp[0] >= 0 and raw.stamp == stamp(Path(raw.path)):
        ctx.read_shas[raw.path] = (raw.stamp, raw.sha256)


def _sha256_read(ctx: _Context, where: Path) -> str | None:
    """The hash of a file read earlier in this ingest and unchanged since (same size and modification
    time), else None: such a file is not hashed again."""
    known = ctx.read_shas.get(str(where))
    return known[1] if known is not None and known[0] == stamp(where) else None


def _peek_pot(ctx: _Context, path: Path, experiment_id: str) -> tuple[str, str]:
    """Check a pot log's header against its sheet row and hash it (unless read earlier in this ingest),
    without keeping its bytes."""
    where = userfiles.resolved(path)
    sha256 = _sha256_read(ctx, where)
    if sha256 is not None:
        head = userfiles.read_head(path, 1 << 16)
    else:
        head, sha256 = userfiles.head_and_sha256(path, "pot", 1 << 16)
    parse_header(head, where, experiment_id)
    return str(where), sha256


def _linked(ctx: _Context, raw: Raw, row, column: str) -> Path:
    """The file a sheet or calibration row names in `column` (charger_log, pot_log): relative to that
    file's folder, and, links followed, inside that folder's tree or the --raw-root folder; anything
    else is refused by name before it is read."""
    value = str(row[column])
    target = userfiles.resolved(Path(raw.path).parent / value)
    roots = [Path(raw.path).parent] + ([ctx.raw_root] if ctx.raw_root is not None else [])
    if not any(target.is_relative_to(root) for root in roots):
        allowed = " or ".join(str(r) for r in roots)
        raise HopstudyError(f"{raw.path}:{row['line_no']}: {column} {value!r} is {target}, outside the raw folder"
                            f" {allowed}; raw files must lie inside it (or name a wider folder with --raw-root)")
    if not os.path.lexists(target):
        raise HopstudyError(f"{raw.path}:{row['line_no']}: {column} {value!r}: no such file ({target})")
    return target


def _expand(paths: list[Path], warnings: list[str]) -> list[Path]:
    """Files named, and the regular files inside folders named (hidden ones skipped); anything that is
    not a regular file inside a folder is skipped with a warning, one named directly is refused."""
    out = []
    for p in paths:
        try:
            is_dir = stat.S_ISDIR(os.stat(p).st_mode)
        except OSError as exc:
            raise HopstudyError(f"{p}: cannot read: {userfiles.os_reason(exc)}") from None
        if not is_dir:
            out.append(p)
            continue
        for q in sorted(p.rglob("*")):
            if q.name.startswith(".") or q.is_dir():
                continue
            if q.is_file():
                out.append(q)
            else:
                warnings.append(f"{q}: skipped (not a regular file)")
    return out


class _NoProtocol(HopstudyError):
    """No protocol given and none stored (a stored one that does not validate is a different error)."""


def _protocol(ctx: _Context) -> Protocol:
    if ctx.protocol is None:
        stored = None
        slots = _slots(ctx)
        if not slots.empty:
            stored = load_protocol_json(ctx.wh, plan_protocol_id(ctx.wh, slots["plan_id"].iloc[0]))
        if stored is None:
            stored = load_protocol_json(ctx.wh)
        if stored is None:
            raise _NoProtocol("no protocol: store a plan first (`hopstudy plan`) or pass the protocol")
        from hopstudy.protocol import stored_protocol

        ctx.protocol = stored_protocol(stored, f"{ctx.wh.path}: stored protocol")
    return ctx.protocol


def _protocol_or_none(ctx: _Context) -> Protocol | None:
    """The protocol if one is given or stored (a charger log ingested on its own may have none yet)."""
    try:
        return _protocol(ctx)
    except _NoProtocol:
        return None


def _slots(ctx: _Context) -> pd.DataFrame:
    if ctx.slots is None:
        ctx.slots = plan_slots(ctx.wh)
    return ctx.slots


def _unchanged(ctx: _Context, raw: Raw, kind: str) -> FileResult | None:
    cur = ingest_sql.current_version(ctx.wh, raw.path)
    if cur and cur[0] == raw.sha256:
        row = ingest_sql.current_line_counts(ctx.wh, raw.path)
        return FileResult(raw.path, kind, raw.sha256, "unchanged", cur[1], int(row[0]), int(row[1]), row[2])
    return None


def _is_new(ctx: _Context, raw: Raw) -> bool:
    """Whether the warehouse has never seen this path or these bytes, nor a sheet row naming the path
    (then nothing about the file needs looking up: no version, clash, link or stored rows)."""
    if ctx.known is None:
        ctx.known = ingest_sql.known_files(ctx.wh)
    return ctx.known.is_new(raw.path, raw.sha256)


def _begin_version(ctx: _Context, raw: Raw, kind: str, lines_total: int, lines_damaged: int,
                   experiment_id: str | None = None) -> tuple[str, int]:
    """Inside a transaction: supersede the old version (if any) and record this one. This may change what
    the warehouse holds in ways `ctx.known` does not follow: it is loaded again (a file new to the
    warehouse goes through `_store_new`)."""
    ctx.known = None
    outcome = "new_version" if ingest_sql.supersede(ctx.wh, raw.path) else "ingested"
    version = ingest_sql.next_version(ctx.wh, raw.path)
    ingest_sql.insert_raw_file(ctx.wh, path=raw.path, sha256=raw.sha256, kind=kind, size=len(raw.data),
                               lines_total=lines_total, lines_damaged=lines_damaged, version=version,
                               experiment_id=experiment_id)
    return outcome, version


# -- charger logs -----------------------------------------------------------------------------

def _charge_log(ctx: _Context, raw: Raw, parsed: ChargeLog | HopstudyError | None = None) -> ChargeLog:
    """The parsed charger log (parsed ahead, or earlier in this ingest by a calibration or a sheet that
    names it, or now)."""
    if isinstance(parsed, HopstudyError):
        raise parsed
    log = parsed or ctx.charge_logs.get(raw.sha256) or parse_charger(raw)
    ctx.charge_logs[raw.sha256] = log
    return log


def _store_charger(ctx: _Context, raw: Raw, log: ChargeLog) -> FileResult:
    new = _is_new(ctx, raw)
    if new:
        return _store_new(ctx, raw, "charger", log.lines_total, log.lines_damaged, None,
                          lambda rows: _new_charger_rows(ctx, rows, raw, log))
    _write_new_files(ctx)
    done = _unchanged(ctx, raw, "charger")
    if done:
        return done
    if ingest_sql.linked_experiments(ctx.wh, "charger", raw.path):
        log.charge_for_experiment(raw.path)
    with ctx.wh.transaction():
        outcome, version = _begin_version(ctx, raw, "charger", log.lines_total, log.lines_damaged)
        ingest_sql.insert_damaged(ctx.wh, raw.sha256, [d[0] for d in log.damaged], [d[1] for d in log.damaged],
                                  [d[2] for d in log.damaged])
        ingest_sql.insert_charge(ctx.wh, raw.sha256, raw.path, _charge_summary(ctx, log))
        ingest_sql.insert_charge_phases(ctx.wh, raw.sha256, log.phases_table)
        ingest_sql.insert_charger_records(ctx.wh, raw.sha256, log.records_table)
        ingest_sql.relink_experiments(ctx.wh, "charger", raw.path, raw.sha256)
    return FileResult(raw.path, "charger", raw.sha256, outcome, version, log.lines_total, log.lines_damaged)


def _charge_summary(ctx: _Context, log: ChargeLog) -> dict:
    summary = log.summary()
    summary["flag_reason"] = _charge_flag(ctx, log)
    return summary


def _new_charger_rows(ctx: _Context, rows: ingest_sql.NewFiles, raw: Raw, log: ChargeLog) -> None:
    rows.damaged_lines(raw.sha256, [d[0] for d in log.damaged], [d[1] for d in log.damaged],
                       [d[2] for d in log.damaged])
    rows.charge(raw.sha256, raw.path, _charge_summary(ctx, log), log.phases_table, log.records_table)


def _store_new(ctx: _Context, raw: Raw, kind: str, lines_total: int, lines_damaged: int,
               experiment_id: str | None, add_rows) -> FileResult:
    """A file the warehouse has never seen, as version 1: its rows (`add_rows` gathers them after its
    raw-file row) join those of its group, written at the group's end, or are written now in a
    transaction of its own."""
    rows = ctx.new_files if ctx.new_files is not None else ingest_sql.NewFiles()
    rows.raw_file(path=raw.path, sha256=raw.sha256, kind=kind, size=len(raw.data), lines_total=lines_total,
                  lines_damaged=lines_damaged, experiment_id=experiment_id)
    add_rows(rows)
    if ctx.new_files is None:
        with ctx.wh.transaction():
            rows.write(ctx.wh)
    ctx.known.add(raw.path, raw.sha256, experiment_id if kind == "pot" else None)
    return FileResult(raw.path, kind, raw.sha256, "ingested", 1, lines_total, lines_damaged, experiment_id)


def _write_new_files(ctx: _Context) -> None:
    """Write the rows gathered so far in this group (before a file that looks up what the warehouse holds)."""
    if ctx.new_files is not None:
        ctx.new_files.write(ctx.wh)


def _charger(ctx: _Context, raw: Raw, parsed: ChargeLog | HopstudyError | None = None) -> FileResult:
    if not _is_new(ctx, raw):
        _write_new_files(ctx)
        done = _unchanged(ctx, raw, "charger")
        if done:
            return done
    return _store_charger(ctx, raw, _charge_log(ctx, raw, parsed))


def _charge_flag(ctx: _Context, log: ChargeLog) -> str | None:
    """Why this charge is flagged (the reader's cross-check, and the end voltage against the protocol's
    storage voltage), or None."""
    reason = log.summary()["flag_reason"]
    protocol = _protocol_or_none(ctx)
    far = _far_from_storage(log, protocol) if protocol is not None and log.check is not None else None
    return "; ".join(r for r in (reason, far) if r) or None


def _far_from_storage(log: ChargeLog, protocol: Protocol) -> str | None:
    """The flag for a charge that ended far from the protocol's storage voltage, if it did."""
    v, target = log.end_voltage_v, protocol.battery.storage_voltage_v
    if v is None or abs(v - target) <= protocol.battery.end_voltage_tolerance_v:
        return None
    return f"charge ended at {v:.3f} V, far from the {target:g} V storage voltage"


def _flagged(ctx: _Context) -> tuple[FlaggedCharge, ...]:
    """The flagged charges among the charger logs of this ingest, as stored now."""
    shas = [f.sha256 for f in ctx.done.values() if f.kind == "charger"]
    if not shas:
        return ()
    rows = ingest_sql.current_charge_flags(ctx.wh, shas)
    rows = rows[rows["flag_reason"].notna()]
    return tuple(FlaggedCharge(r.path, r.charger_sha256, r.flag_reason, _num(r.counter_mah), _num(r.integrated_mah),
                               r.decision, bool(r.in_use)) for r in rows.itertuples(index=False))


def _num(value) -> float | None:
    import pandas as pd
    return None if value is None or pd.isna(value) else float(value)


# -- pot logs ---------------------------------------------------------------------------------

def _pot_clash(ctx: _Context, exp: str, path: str, sha256: str, *, stored_only: bool = False) -> str | None:
    """Why these pot-log bytes cannot be this experiment's log: stored for another experiment, or the
    experiment already has a different current pot log under another path."""
    stored = ingest_sql.pot_experiment(ctx.wh, sha256)
    if stored and stored != exp:
        return f"these bytes are already ingested for experiment {stored}, not {exp}"
    other = None if stored_only else ingest_sql.other_current_pot_log(ctx.wh, exp, path, sha256)
    if other:
        return (f"experiment {exp} already has pot log {other}; to replace it, put the new bytes at {other}"
                " and ingest that (a new version); another study's log belongs in that study's own warehouse")
    return None


def _pot(ctx: _Context, raw: Raw, experiment_id: str | None = None,
         parsed: PotLog | HopstudyError | None = None) -> FileResult:
    wanted = experiment_id or ctx.experiment_id
    new = _is_new(ctx, raw)
    if not new:
        _write_new_files(ctx)
    clash = _pot_clash(ctx, wanted, raw.path, raw.sha256, stored_only=True) if wanted and not new else None
    if clash:
        raise HopstudyError(f"{raw.path}: {clash}")
    done = None if new else _unchanged(ctx, raw, "pot")
    if done:
        return done
    header = parse_header(raw.data, raw.path, wanted)
    exp = header.experiment_id
    if not exp:
        raise HopstudyError(f"{raw.path}:{header.header_lines}: no experiment id: give `# experiment:` in the"
                            " header or --experiment")
    clash = None
    if not new or exp in ctx.known.pot_experiments:
        _write_new_files(ctx)
        clash = _pot_clash(ctx, exp, raw.path, raw.sha256)
    if clash:
        raise HopstudyError(f"{raw.path}: {clash}")
    named_by = [] if new else [e for e in ingest_sql.linked_experiments(ctx.wh, "pot", raw.path) if e != exp]
    if named_by:
        raise HopstudyError(f"{raw.path}:{header.header_lines}: pot log of experiment {exp}, but the sheet names it"
                            f" for {', '.join(named_by)}")
    if isinstance(parsed, HopstudyError):
        raise parsed
    pot = parsed if parsed is not None else read_pot_log(raw.data, raw.path, wanted)
    reasons = [REASONS[int(c)] for c in pot.damaged_reason]
    if new:
        def rows(new_files: ingest_sql.NewFiles) -> None:
            new_files.damaged_lines(raw.sha256, pot.damaged_line_no, reasons, pot.damaged_excerpt)
            new_files.pot_log(raw.sha256, raw.path, pot)

        return _store_new(ctx, raw, "pot", pot.lines_total, pot.lines_damaged, exp, rows)
    with ctx.wh.transaction():
        outcome, version = _begin_version(ctx, raw, "pot", pot.lines_total, pot.lines_damaged, exp)
        ingest_sql.insert_damaged(ctx.wh, raw.sha256, pot.damaged_line_no, reasons, pot.damaged_excerpt)
        if not ingest_sql.pot_stored(ctx.wh, raw.sha256):
            ingest_sql.insert_pot_log(ctx.wh, raw.sha256, raw.path, pot)
        else:
            ingest_sql.make_pot_current(ctx.wh, raw.sha256)
        ingest_sql.relink_experiments(ctx.wh, "pot", raw.path, raw.sha256)
    return FileResult(raw.path, "pot", raw.sha256, outcome, version, pot.lines_total, pot.lines_damaged, exp)


# -- passive-draw calibration -----------------------------------------------------------------

def _excluded(ctx: _Context, raw: Raw, line_no: int, log_raw: Raw, log: ChargeLog) -> str | None:
    """Why a calibration point is left out of the fit: its charge is flagged and not accepted."""
    flag = _charge_flag(ctx, log)
    if flag is None:
        return None
    decision = ingest_sql.charge_decision(ctx.wh, log_raw.sha256, flag) or "pending"
    reason = _exclusion(flag, decision)
    if reason:
        ctx.warnings.append(f"{raw.path}:{line_no}: {log_raw.path}: {reason}; the point is left out of the"
                            " passive-draw fit" + ("" if decision == "rejected" else
                                                   f" until accepted (hopstudy review --accept-charge {log_raw.path})"))
    return reason


def _fit_points(points: pd.DataFrame, protocol: Protocol, source: str):
    """The passive-draw fit of the calibration points that are in it (no `excluded_reason`)."""
    from hopstudy.energy import fit_passive

    used = points[points["excluded_reason"].isna()]
    return fit_passive(used["duration_min"], used["charged_mah"], at_duration_min=protocol.experiment.duration_min,
                       min_points=protocol.passive_draw.min_points,
                       min_r_squared=protocol.passive_draw.min_r_squared, source=source)


def _exclusion(flag: str | None, decision: str | None) -> str | None:
    """Why a calibration point whose charge has this flag and decision is out of the fit (None: it is in)."""
    if flag is None or decision in (None, "unflagged", "accepted"):
        return None
    return f"charge rejected: {flag}" if decision == "rejected" else f"charge flagged, pending review: {flag}"


def _store_fit(wh: Warehouse, sha256: str, fit: dict, points: pd.DataFrame) -> None:
    """Inside a transaction: the fit and points of these calibration bytes replace the ones stored, for
    every path the bytes are current under (a copy's fit is the same fit of the same points)."""
    ingest_sql.retire_passive_rows(wh, sha256)
    ingest_sql.insert_passive(wh, sha256, ingest_sql.current_paths_with(wh, "passive", sha256), fit, points)


def _passive(ctx: _Context, raw: Raw) -> FileResult:
    done = _unchanged(ctx, raw, "passive")
    if done and not _links_changed(ctx, raw, "passive"):
        return done
    from hopstudy.ingest.passive import read_passive

    points, lines_total = read_passive(raw.data, raw.path)
    protocol = _protocol(ctx)
    logs: list[tuple[Raw, ChargeLog]] = []
    points["charger_path"] = None
    points["charger_sha256"] = None
    points["excluded_reason"] = None
    for i, row in points.iterrows():
        if _given(row["charger_log"]):
            log_raw = read_raw(_linked(ctx, raw, row, "charger_log"), "charger")
            log = _charge_log(ctx, log_raw)
            charged = log.charge_for_experiment(log_raw.path)
            if _given(row["charged_mah"]) and abs(row["charged_mah"] - charged) > 1:
                raise HopstudyError(f"{raw.path}:{row['line_no']}: charged_mah {row['charged_mah']:g} contradicts"
                                    f" {log_raw.path} ({charged:g} mAh)")
            points.at[i, "charged_mah"] = charged
            points.at[i, "charger_path"] = log_raw.path
            points.at[i, "charger_sha256"] = log_raw.sha256
            points.at[i, "excluded_reason"] = _excluded(ctx, raw, int(row["line_no"]), log_raw, log)
            logs.append((log_raw, log))
    fit = _fit_points(points, protocol, raw.path)
    for log_raw, log in logs:
        if log_raw.path not in ctx.done:
            ctx.done[log_raw.path] = _store_charger(ctx, log_raw, log)
    with ctx.wh.transaction():
        if done:
            outcome, version = "relinked", done.version
        else:
            outcome, version = _begin_version(ctx, raw, "passive", lines_total, 0)
        _store_fit(ctx.wh, raw.sha256, fit.as_dict() | {"protocol_id": protocol.protocol_id}, points)
    return FileResult(raw.path, "passive", raw.sha256, outcome, version, lines_total, 0)


# -- experiment sheet -------------------------------------------------------------------------

def _passive_not_in_force(ctx: _Context) -> list[str]:
    """A warning for each calibration file this ingest stored whose fit is not the one in force (a
    correction that changes no energy must say so)."""
    stored = [f.path for f in ctx.done.values() if f.kind == "passive" and f.outcome != "unchanged"]
    in_force = ingest_sql.passive_fit_in_force(ctx.wh) if stored else None
    if not in_force:
        return []
    return [f"{path}: its passive-draw fit is not the one in force: {in_force[0]} (calibrated up to"
            f" {_day(in_force[1])}) is; the current calibration file with the latest date is used, then the last"
            " path in order" for path in stored if path != in_force[0]]


def _given(value) -> bool:
    """A filled-in cell (not None, NaN or empty)."""
    import pandas as pd
    return value is not None and not (isinstance(value, float) and pd.isna(value)) and value != ""


def _close(a: float | None, b: float | None) -> bool:
    import pandas as pd
    if a is None or b is None or pd.isna(a) or pd.isna(b):
        return (a is None or pd.isna(a)) and (b is None or pd.isna(b))
    return abs(float(a) - float(b)) <= 1e-9 * max(1.0, abs(float(a)))


UNPLANNED_ADVICE = "if the run really differed from the plan, mark it with notes starting 'unplanned:'"


def _plan_fields(row: pd.Series, by_id: dict[str, pd.Series], conditions: dict[str, str], where: str) -> dict:
    """The plan's slot and condition of a sheet row, or for an unplanned run the condition its code names.
    A typed id or code that is not in the plan or protocol is refused with its close matches (`did you
    mean`), not with the unplanned advice meant for real deviations."""
    exp = row["experiment_id"]
    slot = by_id.get(exp)
    if slot is None and not row["unplanned"]:
        close = suggest(exp, list(by_id))
        if close and _same_numbers(exp, close[0]):
            raise HopstudyError(f"{where}: experiment {exp} is not in the plan; did you mean {close[0]}?")
        hint = f"did you mean {' or '.join(close)}? " if close else ""
        raise HopstudyError(f"{where}: experiment {exp} is not in the plan; {hint}if it is a run the plan does"
                            " not have, mark it with notes starting 'unplanned:'")
    clash = _contradiction(row, slot, conditions) if slot is not None else None
    if clash and not row["unplanned"]:
        raise HopstudyError(f"{where}: {exp}: {clash}")
    if slot is not None and not clash:
        return {"plan_id": slot["plan_id"], "day": int(slot["day"]), "slot": int(slot["slot"]),
                "condition_id": slot["condition_id"]}
    code = row["sheet_code"]
    if not _given(code):
        raise HopstudyError(f"{where}: {exp}: an unplanned run must name its condition in the code column"
                            f" (the protocol's: {', '.join(conditions)})")
    if code not in conditions:
        raise HopstudyError(f"{where}: {exp}: {_unknown_code(code, conditions)}")
    return {"condition_id": conditions[code]}


def _unknown_code(code: str, conditions: dict[str, str], planned: str | None = None) -> str:
    close = suggest(code, list(conditions))
    if planned in close:
        close = [planned] + [c for c in close if c != planned]
    if close:
        return f"code {code} is not a condition of the protocol; did you mean {' or '.join(close)}?"
    return f"code {code} is not a condition of the protocol (its codes: {', '.join(conditions)})"


def _numbers_key(text: str) -> str:
    """Text with each run of digits written without leading zeros, upper case (D03-E6 and d3-e06 agree)."""
    return re.sub(r"[0-9]+", lambda m: m.group().lstrip("0") or "0", text).upper()


def _same_numbers(a: str, b: str) -> bool:
    return _numbers_key(a) == _numbers_key(b)


def suggest(typed: str, choices: list[str]) -> list[str]:
    """Close matches of a typed experiment id or condition code: those equal to it but for leading zeros
    and case (D03-E6 -> D03-E06), else difflib's closest (at most 3)."""
    same = [c for c in choices if _same_numbers(typed, c)]
    return same or difflib.get_close_matches(typed, choices, n=3, cutoff=0.75)


def _contradiction(row: pd.Series, slot: pd.Series, conditions: dict[str, str]) -> str | None:
    """How the sheet's condition columns contradict the plan's slot, with what to do about it."""
    code = row["sheet_code"]
    if _given(code) and str(code) != str(slot["code"]):
        if code not in conditions:
            return _unknown_code(str(code), conditions, str(slot["code"]))
        return f"code {code} contradicts the plan ({slot['code']}); {UNPLANNED_ADVICE}"
    value = row["sheet_controller"]
    if _given(value) and str(value) != str(slot["controller"]):
        return f"controller {value} contradicts the plan ({slot['controller']}); {UNPLANNED_ADVICE}"
    for col in ("foot_radius_m", "extension_gain", "ad_gain"):
        value = row[f"sheet_{col}"]
        if not _given(value):
            if col == "ad_gain" and _given(row["sheet_controller"]) and _given(slot[col]):
                return f"ad_gain is blank but the plan has {slot[col]:g}; {UNPLANNED_ADVICE}"
            continue
        if not _close(value, slot[col]):
            return f"{col} {value:g} contradicts the plan ({slot[col]}); {UNPLANNED_ADVICE}"
    return None


def _day(value) -> str:
    import pandas as pd
    return str(pd.Timestamp(value).date())


def _number_key(value) -> float | None:
    import pandas as pd
    return None if value is None or pd.isna(value) else round(float(value), 6)


def _run_key(exp, date, charged_mah, charger_sha256, pot_sha256, starts, jumps, duration_min) -> tuple:
    """What makes two sheet rows the same run: id, date, charge (charger log bytes, else mAh), pot log
    bytes, starts, jumps, duration."""
    charge = ("log", charger_sha256) if _given(charger_sha256) else ("mah", _number_key(charged_mah))
    pot = pot_sha256 if _given(pot_sha256) else None
    return (exp, _day(date), charge, pot, int(starts), int(jumps), _number_key(duration_min))


class _Claims:
    """The runs other current sheets already hold: by content (each matched once) and by charger log."""

    def __init__(self, others: pd.DataFrame):
        self.by_run: dict[tuple, list[tuple[str, int]]] = {}
        self.by_charger: dict[str, tuple[str, str, int]] = {}
        for r in others.itertuples(index=False):
            key = _run_key(r.experiment_id, r.date, r.sheet_charged_mah, r.charger_sha256, r.pot_sha256, r.starts,
                           r.jumps, r.duration_min)
            self.by_run.setdefault(key, []).append((r.sheet_path, int(r.line_no)))
            for charger in (r.charger_sha256, r.charger_path):
                if _given(charger):
                    self.by_charger.setdefault(charger, (r.experiment_id, r.sheet_path, int(r.line_no)))

    def take_same_run(self, rec: dict) -> tuple[str, int] | None:
        """(sheet, line) of an identical run held by another sheet, which then counts as matched."""
        key = _run_key(rec["experiment_id"], rec["date"], rec["sheet_charged_mah"], rec["charger_sha256"],
                       rec["pot_sha256"], rec["starts"], rec["jumps"], rec["duration_min"])
        held = self.by_run.get(key)
        return held.pop(0) if held else None

    def charger_owner(self, rec: dict) -> tuple[str, str, int] | None:
        return self.by_charger.get(rec["charger_sha256"]) or self.by_charger.get(rec["charger_path"])


def _check_charger_free(claims: _Claims, charger_lines: dict[str, int], rec: dict, where: str) -> None:
    """One charger log is one experiment's recharge: it may back one current run only."""
    path = rec["charger_path"]
    line = charger_lines.get(rec["charger_sha256"]) or charger_lines.get(path)
    if line:
        raise HopstudyError(f"{where}: {rec['experiment_id']}: charger log {path} is already used on line {line}"
                            " of this sheet (one charger log per experiment run)")
    owner = claims.charger_owner(rec)
    if owner:
        raise HopstudyError(f"{where}: {rec['experiment_id']}: charger log {path} already backs experiment"
                            f" {owner[0]} ({owner[1]} line {owner[2]}); one charger log per experiment run")


def _check_pot_free(ctx: _Context, pot_of: dict[str, tuple[str, int]], rec: dict, where: str) -> None:
    """Before anything is written: the pot log may not clash with the experiment's current pot log."""
    exp, path = rec["experiment_id"], rec["pot_path"]
    mine = pot_of.get(exp)
    if mine and mine[0] != path:
        raise HopstudyError(f"{where}: {exp}: pot log {path} differs from {mine[0]} on line {mine[1]}"
                            " (one pot log per experiment)")
    clash = _pot_clash(ctx, exp, path, rec["pot_sha256"])
    if clash:
        raise HopstudyError(f"{where}: pot log {path}: {clash}")


def _file_sha256(path: str) -> str | None:
    """SHA-256 of a file's bytes as they are now (None when it cannot be read, or is no longer a regular
    file within the size limit: never opened then, so a FIFO put in its place cannot block)."""
    try:
        return userfiles.head_and_sha256(path, "pot", 0)[1]
    except HopstudyError:
        return None


def _links_changed(ctx: _Context, raw: Raw, kind: str = "sheet") -> bool:
    """Whether any charger or pot log the current rows of this sheet (or passive calibration) name has
    other bytes on disk now (a log read earlier in this ingest and unchanged since is not hashed again)."""
    return any((_sha256_read(ctx, Path(path)) or _file_sha256(path)) != sha
               for path, sha in ingest_sql.linked_logs(ctx.wh, kind, raw.sha256))


def _logs_held_elsewhere(ctx: _Context, raw: Raw) -> None:
    """Take in, as new versions, the charger and pot logs this sheet names whose bytes changed on disk
    while the rows naming them are held by another current sheet (a copy of this one whose rows matched
    this one's): stored as when the log itself is ingested, its rows relinked, so the change is neither
    missed (this sheet holds no row naming the log) nor refused as a second use of the log."""
    if len(ingest_sql.current_paths(ctx.wh, "sheet")) < 2:
        return
    from hopstudy.ingest.sheet import read_table

    held = ingest_sql.current_version(ctx.wh, raw.path)
    own = {p for p, _ in ingest_sql.linked_logs(ctx.wh, "sheet", held[0])} if held else set()
    for line, cells in read_table(raw.data, raw.path, RowErrors()).rows:
        for column, kind in (("charger_log", "charger"), ("pot_log", "pot")):
            if not cells.get(column):
                continue
            try:
                path = _linked(ctx, raw, {column: cells[column], "line_no": line}, column)
            except HopstudyError:
                continue  # refused by name where the sheet's rows are read, if it is this sheet's to hold
            stored = ingest_sql.current_version(ctx.wh, str(path))
            if str(path) in own or str(path) in ctx.done or stored is None or _file_sha256(str(path)) == stored[0]:
                continue
            log_raw = read_raw(path, kind)
            ctx.done[log_raw.path] = (_pot(ctx, log_raw, cells.get("experiment_id")) if kind == "pot"
                                      else _charger(ctx, log_raw))


def _plan_takes(rows: pd.DataFrame, by_id: dict[str, pd.Series], conditions: dict[str, str]) -> bool:
    """Whether a plan takes every row of a sheet as it stands (no row refused)."""
    for _, row in rows.iterrows():
        try:
            _plan_fields(row, by_id, conditions, "")
        except HopstudyError:
            return False
    return True


def _sheet_plan(ctx: _Context, raw: Raw, rows: pd.DataFrame) -> tuple[Protocol, dict[str, pd.Series], dict[str, str]]:
    """The protocol, slots by experiment id and condition ids by code of the plan a sheet is recorded
    against. A warehouse can hold several studies' plans: a corrected or grown sheet stays with the plan
    its rows were stored under while that plan takes every row, else it goes to the newest plan that takes
    every row (a re-plan, a new sheet of an older study), else to the newest plan (whose refusals are
    then the rows' errors). With a protocol given, only that protocol's plans are candidates."""
    plans = plan_sql.plans_newest_first(ctx.wh)
    if ctx.protocol_given:
        plans = [p for p in plans if p[1] == ctx.protocol.protocol_id]
    if not plans:
        protocol = _protocol(ctx)
        slots = _slots(ctx)
        by_id = {r["experiment_id"]: r for _, r in slots.iterrows()} if not slots.empty else {}
        return protocol, by_id, _condition_ids(ctx, protocol.protocol_id)
    if len(plans) > 1:
        stored = ingest_sql.sheet_plan_ids(ctx.wh, raw.path, raw.sha256)
        for plan_id, protocol_id in [p for p in plans if p[0] in stored] + [p for p in plans if p[0] not in stored]:
            terms = _plan_terms(ctx, plan_id, protocol_id)
            if _plan_takes(rows, *terms[1:]):
                return terms
    return _plan_terms(ctx, *plans[0])


def _condition_ids(ctx: _Context, protocol_id: str) -> dict[str, str]:
    conditions = ingest_sql.conditions_frame(ctx.wh, protocol_id)
    return dict(zip(conditions["code"], conditions["condition_id"]))


def _plan_terms(ctx: _Context, plan_id: str, protocol_id: str) -> tuple[Protocol, dict[str, pd.Series], dict[str, str]]:
    from hopstudy.protocol import stored_protocol

    if ctx.protocol_given and ctx.protocol.protocol_id == protocol_id:
        protocol = ctx.protocol
    else:
        protocol = stored_protocol(load_protocol_json(ctx.wh, protocol_id), f"{ctx.wh.path}: stored protocol")
    slots = plan_slots(ctx.wh, plan_id)
    by_id = {r["experiment_id"]: r for _, r in slots.iterrows()}
    return protocol, by_id, _condition_ids(ctx, protocol_id)


def _sheet(ctx: _Context, raw: Raw) -> FileResult:
    import pandas as pd

    from hopstudy.ingest.sheet import read_sheet

    _logs_held_elsewhere(ctx, raw)
    done = _unchanged(ctx, raw, "sheet")
    if done and not _links_changed(ctx, raw):
        return done
    bad = RowErrors()
    rows, lines_total = read_sheet(raw.data, raw.path, bad)
    protocol, by_id, conditions = _sheet_plan(ctx, raw, rows)
    parsed: dict[str, tuple[Raw, ChargeLog]] = {}
    chargers: dict[str, tuple[Raw, ChargeLog]] = {}
    charger_lines: dict[str, int] = {}
    pots: list[tuple[str, str]] = []
    pot_of: dict[str, tuple[str, int]] = {}
    seen = ingest_sql.runs_so_far(ctx.wh, raw.path)
    claims = _Claims(ingest_sql.other_sheet_runs(ctx.wh, raw.path))
    elsewhere = ingest_sql.runs_of_other_designs(ctx.wh, raw.path, plan_sql.versions_of_design(ctx.wh, protocol.protocol_id))
    out = []
    for _, row in rows.iterrows():
        with bad.row(int(row["line_no"])):
            where = f"{raw.path}:{row['line_no']}"
            exp = row["experiment_id"]
            rec = row.to_dict()
            rec.update(plan_id=None, day=None, slot=None, condition_id=None, charger_path=None,
                       charger_sha256=None, pot_path=None, pot_sha256=None)
            if exp in elsewhere:
                pid, path, line = elsewhere[exp]
                raise HopstudyError(
                    f"{where}: experiment {exp} is already a run of another study ({path} line {line}, protocol"
                    f" version {pid}, another design): experiment and jump ids are the warehouse's, so another"
                    " study needs its own warehouse (--warehouse FILE on plan, ingest and every later command)")
            rec.update(_plan_fields(row, by_id, conditions, where))
            if _given(row["charger_log"]):
                log_raw = read_raw(_linked(ctx, raw, row, "charger_log"), "charger")
                if log_raw.path not in parsed:
                    parsed[log_raw.path] = (log_raw, _charge_log(ctx, log_raw))
                charged = parsed[log_raw.path][1].charge_for_experiment(log_raw.path)
                if _given(row["sheet_charged_mah"]) and abs(row["sheet_charged_mah"] - charged) > 1:
                    raise HopstudyError(f"{where}: charged_mah {row['sheet_charged_mah']:g} contradicts {log_raw.path}"
                                        f" ({charged:g} mAh)")
                rec.update(charger_path=log_raw.path, charger_sha256=log_raw.sha256, sheet_charged_mah=None)
            if _given(row["pot_log"]):
                pot_path, pot_sha = _peek_pot(ctx, _linked(ctx, raw, row, "pot_log"), exp)
                rec.update(pot_path=pot_path, pot_sha256=pot_sha)
            same = claims.take_same_run(rec)
            if same:
                ctx.warnings.append(f"{where}: {exp} skipped: already ingested from {same[0]} line {same[1]}")
                continue
            if rec["charger_sha256"]:
                _check_charger_free(claims, charger_lines, rec, where)
                charger_lines[rec["charger_sha256"]] = charger_lines[rec["charger_path"]] = int(rec["line_no"])
                chargers[rec["charger_path"]] = parsed[rec["charger_path"]]
            if rec["pot_path"]:
                _check_pot_free(ctx, pot_of, rec, where)
                pot_of[exp] = (rec["pot_path"], int(rec["line_no"]))
                pots.append((rec["pot_path"], exp))
            seen[exp] = seen.get(exp, 0) + 1
            rec["run"] = seen[exp]
            out.append(rec)
    bad.check()
    held, ctx.protocol = ctx.protocol, protocol  # the sheet's charges are checked against its own protocol
    try:
        for log_raw, log in chargers.values():
            if log_raw.path not in ctx.done:
                ctx.done[log_raw.path] = _store_charger(ctx, log_raw, log)
    finally:
        ctx.protocol = held
    for pot_path, exp in pots:
        if pot_path not in ctx.done:
            ctx.done[pot_path] = _pot(ctx, read_raw(Path(pot_path), "pot"), exp)
    frame = pd.DataFrame(out, columns=list(rows.columns) + ["plan_id", "day", "slot", "condition_id", "charger_path",
                                                            "charger_sha256", "pot_path", "pot_sha256", "run"])
    frame = frame.loc[:, ~frame.columns.duplicated()]
    frame["protocol_id"] = protocol.protocol_id
    frame["conversion_voltage_v"] = protocol.battery.conversion_voltage_v
    frame["storage_voltage_v"] = protocol.battery.storage_voltage_v
    frame["end_voltage_tolerance_v"] = protocol.battery.end_voltage_tolerance_v
    with ctx.wh.transaction():
        if done:
            ingest_sql.retire_sheet_rows(ctx.wh, raw.sha256)
            outcome, version = "relinked", done.version
        else:
            outcome, version = _begin_version(ctx, raw, "sheet", lines_total, 0)
        for log_raw, log in chargers.values():
            far = _far_from_storage(log, protocol)
            if far:
                ingest_sql.add_charge_flag(ctx.wh, log_raw.sha256, far)
        if not frame.empty:
            ingest_sql.insert_experiments(ctx.wh, raw.sha256, raw.path, frame)
    return FileResult(raw.path, "sheet", raw.sha256, outcome, version, lines_total, 0)


_HANDLERS = {"charger": _charger, "pot": _pot, "passive": _passive, "sheet": _sheet}


def _raw_root(raw_root: str | Path | None) -> Path | None:
    if raw_root is None:
        return None
    try:
        is_dir = stat.S_ISDIR(os.stat(raw_root).st_mode)
    except OSError as exc:
        raise HopstudyError(f"--raw-root {raw_root}: cannot read: {userfiles.os_reason(exc)}") from None
    if not is_dir:
        raise HopstudyError(f"--raw-root {raw_root}: not a folder")
    return userfiles.resolved(raw_root)


def _store(ctx: _Context, raw: Raw, kind: str, parsed=None) -> FileResult:
    """Run the kind's handler; a warehouse or OS failure (disk full, ...) becomes one line naming the file.
    Sheets and calibrations write rows `ctx.known` does not follow (experiment rows name logs): it is
    loaded again after them."""
    try:
        return _HANDLERS[kind](ctx, raw) if parsed is None else _HANDLERS[kind](ctx, raw, parsed=parsed)
    except WarehouseWriteError as exc:
        raise HopstudyError(f"{raw.path}: not stored: {exc}") from exc
    except DatabaseError as exc:
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise HopstudyError(f"{raw.path}: not stored: the warehouse {ctx.wh.path} failed: {reason}") from exc
    except OSError as exc:
        raise HopstudyError(f"{raw.path}: not stored: {userfiles.os_reason(exc)}") from exc
    finally:
        if kind in ("sheet", "passive"):
            ctx.known = None


def refit_passive_naming(wh: Warehouse, charger_sha256: str) -> list[str]:
    """Re-fit every current passive-draw calibration that names this charger log, from its stored points
    (after a decision on the charge changed which points are in the fit); returns the files re-fitted."""
    ctx = _Context(wh, None, None, None)
    protocol = _protocol(ctx)
    refitted = []
    for sha256 in ingest_sql.passive_files_naming(wh, charger_sha256):
        points = ingest_sql.passive_points(wh, sha256)
        points["excluded_reason"] = [_exclusion(f, d) for f, d in zip(points["charge_flag"], points["charge_decision"])]
        paths = ingest_sql.current_paths_with(wh, "passive", sha256)
        fit = _fit_points(points, protocol, paths[0])
        with wh.transaction():
            _store_fit(wh, sha256, fit.as_dict() | {"protocol_id": protocol.protocol_id}, points)
        refitted += paths
    return sorted(refitted)


def ingest_paths(wh: Warehouse, paths, kind: str | None = None, experiment_id: str | None = None,
                 protocol: Protocol | None = None, raw_root: str | Path | None = None,
                 keep_going: bool = False, early: ReadAhead | None = None) -> IngestReport:
    """Ingest raw files (or folders of them); the sheet's charger_log and pot_log are followed, and must
    lie inside the sheet's folder or `raw_root`. Each file is atomic. A bad file raises its error, or
    with `keep_going` is refused (listed in `refused` with every reason) and the other files go on.
    `early`: `ReadAhead.early` of the same paths, kind and experiment id, started before the warehouse
    was opened (used if it read the logs this ingest reads first)."""
    if kind is not None:
        check_kind(kind)
    if experiment_id is not None:
        fields.experiment_id(experiment_id, "--experiment", None)
    ctx = _Context(wh, protocol, kind, experiment_id, raw_root=_raw_root(raw_root), protocol_given=protocol is not None)
    if str(wh.path) != ":memory:":
        ingest_sql.set_memory_limit(wh)
    refused: dict[str, Refusal] = {}

    def attempt(path: object, step):
        """Run one file's step; its error is raised, or with keep_going kept as the file's refusal."""
        try:
            return step()
        except HopstudyError as exc:
            if not keep_going:
                raise
            refused.setdefault(str(path), Refusal(str(path), tuple(str(exc).splitlines())))
            return None

    explicit = {userfiles.resolved(p) for p in paths}
    jobs = []
    expanded = [q for p in paths for q in attempt(p, lambda p=p: _expand([Path(p)], ctx.warnings)) or ()]
    for p in expanded:
        found = kind if kind is not None else attempt(p, lambda p=p: _detect(p, explicit, ctx.warnings))
        if found is not None:
            jobs.append((ORDER[found], str(p), p, found))
    jobs.sort()
    logs, stored = [(p, k) for _, _, p, k in jobs], ingest_sql.current_shas(wh)
    ahead = (early and early.resume(logs, experiment_id, stored)) or ReadAhead(logs, experiment_id, stored)
    try:
        before = ingest_sql.experiments_snapshot(wh)  # while the first logs are read
        group: list[tuple[Path, str]] = []
        for _, _, p, k in jobs:
            if k in ReadAhead.KINDS:
                group.append((p, k))
                if len(group) == _GROUP_FILES:
                    _ingest_group(ctx, group, ahead, attempt)
                    group = []
                continue
            _ingest_group(ctx, group, ahead, attempt)
            group = []
            attempt(p, lambda p=p, k=k: _ingest_one(ctx, p, k, ahead.take(k)))
        _ingest_group(ctx, group, ahead, attempt)
    finally:
        ahead.close()
    if any(f.kind == "charger" and f.outcome == "new_version" for f in ctx.done.values()):
        for path in ingest_sql.current_paths(wh, "passive"):
            if path not in ctx.done and Path(path).exists():
                attempt(path, lambda path=path: _ingest_one(ctx, Path(path), "passive"))
    ctx.warnings.extend(_passive_not_in_force(ctx))
    pva = [dict(zip(PLAN_VS_ACTUAL_COLUMNS, r)) for r in plan_vs_actual_rows(wh, _plan_of_sheets(ctx))]
    missing = tuple(r["experiment_id"] for r in pva if r["status"] == "missing")
    unplanned = tuple(r["experiment_id"] for r in pva if r["status"] == "unplanned")
    repeated = [r for r in pva if r["status"] == "repeated"]
    if repeated:
        ctx.warnings.append("repeated runs (each counted): "
                            + ", ".join(f"{r['experiment_id']} x{r['runs']}" for r in repeated))
    changes = describe_changes(before, ingest_sql.experiments_snapshot(wh))
    return IngestReport(tuple(ctx.done.values()), missing, unplanned, tuple(ctx.warnings),
                        tuple(r["experiment_id"] for r in repeated), changes, _flagged(ctx),
                        tuple(refused.values()))


def _plan_of_sheets(ctx: _Context) -> str | None:
    """The one plan the sheets of this ingest are recorded against (its deviations are the ingest's to
    show), or None for the newest plan (no sheet, or sheets of several plans)."""
    plans = set()
    for f in ctx.done.values():
        if f.kind == "sheet":
            plans |= ingest_sql.sheet_plan_ids(ctx.wh, f.path, f.sha256)
    return plans.pop() if len(plans) == 1 else None


def _detect(p: Path, explicit: set[Path], warnings: list[str]) -> str | None:
    """The kind of raw file `p` is; one found inside a folder that is no raw file is skipped with a
    warning, one named directly is refused."""
    try:
        return detect_kind(userfiles.read_head(p, 8192), p)
    except HopstudyError:
        if userfiles.resolved(p) in explicit:
            raise
        warnings.append(f"{p}: skipped (not a raw file hopstudy knows)")
        return None


_GROUP_FILES = 8


def _ingest_group(ctx: _Context, files: list[tuple[Path, str]], ahead: ReadAhead, attempt) -> None:
    """Pot and charger logs (read ahead) stored in one transaction, so a study pays one commit per
    group rather than per file; the rows of its files new to the warehouse are gathered and written at
    its end, one INSERT per table. Any error rolls the whole group back, and its files are then ingested
    one by one as usual: each is still stored whole or not at all, with its own error or refusal."""
    if len(files) < 2:
        for p, k in files:
            attempt(p, lambda p=p, k=k: _ingest_one(ctx, p, k, ahead.take(k)))
        return
    done_before = dict(ctx.done)
    taken: list[Future | None] = []
    ctx.new_files = ingest_sql.NewFiles()
    try:
        with ctx.wh.transaction():
            for p, k in files:
                taken.append(ahead.take(k))
                _ingest_one(ctx, p, k, taken[-1])
            ctx.new_files.write(ctx.wh)
    except (HopstudyError, DatabaseError, OSError):
        ctx.new_files = None
        ctx.done.clear()
        ctx.done.update(done_before)
        ctx.known = None
        for i, (p, k) in enumerate(files):
            got = taken[i] if i < len(taken) else ahead.take(k)
            attempt(p, lambda p=p, k=k, got=got: _ingest_one(ctx, p, k, got))
    finally:
        ctx.new_files = None


def _ingest_one(ctx: _Context, p: Path, kind: str, ahead: Future | None = None) -> None:
    raw, parsed = ahead.result() if ahead is not None else (read_raw(p, kind), None)
    _remember(ctx, raw)
    if raw.path not in ctx.done:
        ctx.done[raw.path] = _store(ctx, raw, kind, parsed)


_WATCHED = (("date", "date"), ("starts", "starts"), ("jumps", "jumps"), ("duration_min", "duration"),
            ("charged_mah", "charge mAh"), ("passive_mah", "passive mAh"), ("joules_per_jump", "J/jump"),
            ("status", "status"), ("condition_id", "condition"))


def _shown(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, datetime):
        return str(value.date())
    return str(value)


_SAME_RUN = (("sheet_path", "line_no", "inputs_sha256"), ("sheet_path", "inputs_sha256"), ("sheet_path", "line_no"))


def _paired_runs(before: dict[tuple[str, int], dict], after: dict[tuple[str, int], dict]):
    """The runs of each experiment before and after an ingest, paired by what they are (sheet, line and
    inputs; then sheet and inputs, for a row that moved; then sheet and line, for a corrected row; then
    the one run left on each side), not by run number, which a run added or removed before them shifts.
    Returns (pairs, added, removed)."""
    pairs, added, removed = [], [], []
    for exp in dict.fromkeys(k[0] for k in [*after, *before]):
        olds = [k for k in before if k[0] == exp]
        news = [k for k in after if k[0] == exp]
        for cols in _SAME_RUN:
            for old in list(olds):
                new = next((n for n in news if all(_shown(before[old][c]) == _shown(after[n][c]) for c in cols)),
                           None)
                if new is not None:
                    pairs.append((old, new))
                    olds.remove(old)
                    news.remove(new)
        if len(olds) == 1 and len(news) == 1:
            pairs.append((olds.pop(), news.pop()))
        removed += olds
        added += news
    return pairs, added, removed


def describe_changes(before: dict[tuple[str, int], dict], after: dict[tuple[str, int], dict]) -> tuple[str, ...]:
    """What an ingest changed in the `experiments` view (two `experiments_snapshot`s), experiment by
    experiment: added and removed runs, changed cells (old -> new), replaced charger or pot logs. A
    passive-fit change that moves every experiment is said once."""
    out = []
    pairs, added, removed = _paired_runs(before, after)
    several = {k[0] for k in [*before, *after] if k[1] > 1}

    def runs(keys) -> str:
        return ", ".join(f"{e} (run {r})" if e in several else e for e, r in keys)

    if added:
        out.append(f"{len(added)} experiment run(s) added: {runs(added)}")
    if removed:
        out.append(f"{len(removed)} experiment run(s) no longer on any sheet: {runs(removed)}")

    def moved(pair, col) -> bool:
        return _shown(before[pair[0]][col]) != _shown(after[pair[1]][col])

    passive_moved = [p for p in pairs if moved(p, "passive_mah")]
    skip = {"passive_mah", "joules_per_jump"} if 1 < len(passive_moved) == len(pairs) else set()
    if skip:
        out.append(f"passive-draw fit changed: passive mAh of all {len(pairs)} experiment runs recomputed")
    for pair in pairs:
        old, new = before[pair[0]], after[pair[1]]
        parts = [f"{label} {_shown(old[col])} -> {_shown(new[col])}" for col, label in _WATCHED
                 if col not in skip and moved(pair, col)]
        if moved(pair, "charger_sha256"):
            parts.append("charger log replaced")
        if moved(pair, "pot_sha256"):
            parts.append("pot log replaced (run `hopstudy jumps`: only jumps whose samples changed go back to"
                         " pending)")
        if parts:
            out.append(f"{runs([pair[1]])}: " + "; ".join(parts))
    return tuple(out)
