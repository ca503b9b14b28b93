"""Storage for ingest: raw file versions, damaged lines, pot samples, charges and charger records,
passive fits, experiments.

Bulk data goes in through Arrow tables registered with DuckDB (one INSERT ... SELECT per table),
never row by row. Callers wrap each file in `wh.transaction()` so a file lands whole or not at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd
import pyarrow as pa

from hopstudy.store.db import Warehouse


def _arrow(values, kind: pa.DataType | None = None) -> pa.Array:
    """An Arrow column from a numpy array (its buffer, no copy) or a list (pyarrow's typed conversions
    import pandas, which an ingest of a pot log otherwise never needs)."""
    if isinstance(values, np.ndarray) and values.dtype.kind in "iuf":
        values = np.ascontiguousarray(values)
        out = pa.Array.from_buffers(pa.from_numpy_dtype(values.dtype), len(values), [None, pa.py_buffer(values)])
    else:
        out = pa.array(values.tolist() if isinstance(values, np.ndarray) else list(values))
    return out if kind is None or out.type == kind else out.cast(kind)


def _repeated(text: str, n: int) -> pa.Array:
    """`text` n times as an Arrow string column (from its buffers: `pa.array` would import pandas)."""
    data = text.encode()
    offsets = np.arange(n + 1, dtype=np.int32) * len(data)
    return pa.Array.from_buffers(pa.string(), n, [None, pa.py_buffer(offsets), pa.py_buffer(data * n)])


if TYPE_CHECKING:
    from hopstudy.ingest.stringpot import PotLog

_DERIVED = ("pot_logs", "charges", "charger_records", "charge_phases", "passive_fits", "passive_calibrations",
            "experiments_raw")


def set_memory_limit(wh: Warehouse, limit: str = "512MB") -> None:
    """Keep DuckDB's buffer pool bounded during long ingests."""
    wh.con.execute(f"SET memory_limit = '{limit}'")


def current_shas(wh: Warehouse) -> dict[str, str]:
    """Path -> SHA-256 of every file's current version (what an ingest need not parse again)."""
    return dict(wh.con.execute("SELECT path, arg_max(sha256, version) FROM raw_files WHERE status = 'current'"
                               " GROUP BY path").fetchall())


@dataclass
class KnownFiles:
    """What the warehouse already holds of raw files, loaded once for an ingest: every path and SHA-256
    in raw_files (any status) and pot_logs, the log paths experiment rows name, the experiments that
    have a pot log. A file outside all of them has no version, clash, link or stored rows to look up."""

    paths: set[str]
    shas: set[str]
    linked_paths: set[str]
    pot_experiments: set[str]

    def is_new(self, path: str, sha256: str) -> bool:
        return path not in self.paths and path not in self.linked_paths and sha256 not in self.shas

    def add(self, path: str, sha256: str, experiment_id: str | None = None) -> None:
        """A file this ingest stored through the new-file path."""
        self.paths.add(path)
        self.shas.add(sha256)
        if experiment_id is not None:
            self.pot_experiments.add(experiment_id)


def known_files(wh: Warehouse) -> KnownFiles:
    def column(sql: str) -> set[str]:
        return {r[0] for r in wh.con.execute(sql).fetchall() if r[0] is not None}

    return KnownFiles(
        paths=column("SELECT DISTINCT path FROM raw_files"),
        shas=column("SELECT sha256 FROM raw_files UNION SELECT source_sha256 FROM pot_logs"),
        linked_paths=column("SELECT charger_path FROM experiments_raw UNION SELECT pot_path FROM experiments_raw"),
        pot_experiments=column("SELECT DISTINCT experiment_id FROM pot_logs"),
    )


def current_version(wh: Warehouse, path: str) -> tuple[str, int] | None:
    """(sha256, version) of the current version of a path, if any."""
    row = wh.con.execute(
        "SELECT sha256, version FROM raw_files WHERE path = ? AND status = 'current'"
        " ORDER BY version DESC LIMIT 1",
        [path],
    ).fetchone()
    return (row[0], int(row[1])) if row else None


def current_line_counts(wh: Warehouse, path: str) -> tuple[int, int, str | None]:
    """(lines_total, lines_damaged, experiment_id) of the current version of a path."""
    row = wh.con.execute(
        "SELECT lines_total, lines_damaged, experiment_id FROM raw_files WHERE path = ? AND status = 'current'",
        [path]).fetchone()
    return int(row[0]), int(row[1]), row[2]


def sha_is_current(wh: Warehouse, sha256: str, kind: str) -> str | None:
    """The path under which these bytes are already current, if any."""
    row = wh.con.execute(
        "SELECT path FROM raw_files WHERE sha256 = ? AND kind = ? AND status = 'current' LIMIT 1",
        [sha256, kind],
    ).fetchone()
    return row[0] if row else None


def next_version(wh: Warehouse, path: str) -> int:
    return int(wh.con.execute("SELECT coalesce(max(version), 0) + 1 FROM raw_files WHERE path = ?",
                              [path]).fetchone()[0])


def supersede(wh: Warehouse, path: str) -> list[str]:
    """Mark the current version of a path superseded and everything derived from it stale, jump
    detections of a superseded pot log included. Bytes still current under another path keep their rows."""
    shas = [r[0] for r in wh.con.execute(
        "SELECT sha256 FROM raw_files WHERE path = ? AND status = 'current'", [path]).fetchall()]
    if not shas:
        return []
    wh.con.execute("UPDATE raw_files SET status = 'superseded', superseded_at = now()"
                   " WHERE path = ? AND status = 'current'", [path])
    gone = [r[0] for r in wh.con.execute(
        "SELECT s FROM (SELECT unnest(?::TEXT[]) AS s) WHERE s NOT IN"
        " (SELECT sha256 FROM raw_files WHERE status = 'current')", [shas]).fetchall()]
    _leave_path(wh, path, [s for s in shas if s not in gone])
    if not gone:
        return shas
    for table in _DERIVED:
        wh.con.execute(
            f"UPDATE {table} SET status = 'stale' WHERE source_sha256 IN (SELECT unnest(?::TEXT[]))"
            " AND status = 'current'",
            [gone],
        )
    wh.con.execute("UPDATE experiments_raw SET superseded_at = now() WHERE source_sha256 IN"
                   " (SELECT unnest(?::TEXT[])) AND status = 'stale' AND superseded_at IS NULL", [gone])
    wh.con.execute("UPDATE jump_detections SET stale = TRUE WHERE source_sha256 IN (SELECT unnest(?::TEXT[]))"
                   " AND NOT stale", [gone])
    return shas


def _leave_path(wh: Warehouse, path: str, shas: list[str]) -> None:
    """Superseded bytes still current under another path (a copy): the rows that name this path as
    their source are no longer current (a charge and a passive fit are stored per path, so the copy has
    its own), and the sheet rows these bytes hold now come from the copy (its rows were matched to them)."""
    if not shas:
        return
    for table in ("charges", "passive_fits"):
        wh.con.execute(f"UPDATE {table} SET status = 'stale' WHERE path = ? AND status = 'current'"
                       " AND source_sha256 IN (SELECT unnest(?::TEXT[]))", [path, shas])
    wh.con.execute(
        "UPDATE experiments_raw AS e SET sheet_path = (SELECT min(r.path) FROM raw_files r WHERE r.kind = 'sheet'"
        " AND r.status = 'current' AND r.sha256 = e.source_sha256)"
        " WHERE e.sheet_path = ? AND e.status = 'current' AND e.source_sha256 IN (SELECT unnest(?::TEXT[]))",
        [path, shas])


_INPUTS_SHA = ("experiment_inputs_sha256(experiment_id, date, starts, jumps, duration_min, sheet_charged_mah,"
               " charger_sha256, pot_sha256, notes, condition_id)")
_LINK_COLUMN = {"charger": ("charger_path", "charger_sha256"), "pot": ("pot_path", "pot_sha256")}


def linked_experiments(wh: Warehouse, kind: str, path: str) -> list[str]:
    """Experiment ids of the current sheet rows that name this charger or pot log."""
    col, _ = _LINK_COLUMN[kind]
    return [r[0] for r in wh.con.execute(
        f"SELECT DISTINCT experiment_id FROM experiments_raw WHERE status = 'current' AND {col} = ?"
        " ORDER BY 1", [path]).fetchall()]


def relink_experiments(wh: Warehouse, kind: str, path: str, sha256: str) -> int:
    """Inside the transaction of a new version of a linked log: the current sheet rows that name it
    become a new version pointing at the new bytes (the old rows are kept as history)."""
    col, sha_col = _LINK_COLUMN[kind]
    where = f"status = 'current' AND {col} = ? AND {sha_col} IS DISTINCT FROM ?"
    n = int(wh.con.execute(
        f"INSERT INTO experiments_raw SELECT * REPLACE (? AS {sha_col}, now() AS ingested_at,"
        f" NULL::TIMESTAMPTZ AS superseded_at, NULL::TEXT AS inputs_sha256) FROM experiments_raw WHERE {where}",
        [sha256, path, sha256]).fetchone()[0])
    if n:
        wh.con.execute(f"UPDATE experiments_raw SET status = 'stale', superseded_at = now() WHERE {where}",
                       [path, sha256])
        _fill_inputs_sha(wh)
    return n


def retire_sheet_rows(wh: Warehouse, sheet_sha256: str) -> None:
    """The current rows of a sheet whose bytes did not change but whose linked logs did: they are
    replaced by rows made from the new logs."""
    wh.con.execute("UPDATE experiments_raw SET status = 'stale', superseded_at = now()"
                   " WHERE source_sha256 = ? AND status = 'current'", [sheet_sha256])


def current_paths(wh: Warehouse, kind: str) -> list[str]:
    """Paths of the current raw files of one kind."""
    return [r[0] for r in wh.con.execute(
        "SELECT DISTINCT path FROM raw_files WHERE kind = ? AND status = 'current' ORDER BY 1", [kind]).fetchall()]


def retire_passive_rows(wh: Warehouse, passive_sha256: str) -> None:
    """The fit and points of a calibration file whose bytes did not change but whose charger logs did."""
    for table in ("passive_fits", "passive_calibrations"):
        wh.con.execute(f"UPDATE {table} SET status = 'stale' WHERE source_sha256 = ? AND status = 'current'",
                       [passive_sha256])


def passive_fit_in_force(wh: Warehouse) -> tuple[str, object] | None:
    """(path, latest calibration date) of the calibration file whose fit is in force, if any."""
    return wh.con.execute(
        "SELECT f.path, (SELECT max(p.date) FROM passive_calibrations p WHERE p.source_sha256 = f.source_sha256"
        " AND p.status = 'current') FROM passive_fit_current f").fetchone()


def charge_decision(wh: Warehouse, charger_sha256: str, flag_reason: str) -> str | None:
    """The decision in force on this charger log's charge with this flag ('accepted', 'rejected'), if any."""
    row = wh.con.execute(
        "SELECT decision FROM charge_decisions WHERE charger_sha256 = ? AND flag_reason = ?"
        " ORDER BY decided_at DESC, decision_id DESC LIMIT 1", [charger_sha256, flag_reason]).fetchone()
    return row[0] if row else None


def passive_files_naming(wh: Warehouse, charger_sha256: str) -> list[str]:
    """SHA-256 of the current passive-draw calibration files whose current points name this charger log."""
    return [r[0] for r in wh.con.execute(
        "SELECT DISTINCT r.sha256 FROM passive_calibrations p JOIN raw_files r ON r.sha256 = p.source_sha256"
        " AND r.kind = 'passive' AND r.status = 'current'"
        " WHERE p.status = 'current' AND p.charger_sha256 = ? ORDER BY 1", [charger_sha256]).fetchall()]


def passive_points(wh: Warehouse, passive_sha256: str) -> pd.DataFrame:
    """The current points of one calibration file, each once with its charge's flag and the decision in
    force (both follow the log's bytes, so a copy of the log under another path gives the same)."""
    return wh.query_df(
        "SELECT p.line_no, p.date, p.duration_min, p.charged_mah, p.charger_path, p.charger_sha256, p.notes,"
        " c.flag_reason AS charge_flag, c.decision AS charge_decision"
        " FROM passive_calibrations p LEFT JOIN (SELECT DISTINCT ON (charger_sha256) charger_sha256, flag_reason,"
        " decision FROM charge_review ORDER BY charger_sha256, path) c ON c.charger_sha256 = p.charger_sha256"
        " WHERE p.source_sha256 = ? AND p.status = 'current' ORDER BY p.line_no", [passive_sha256])


def linked_logs(wh: Warehouse, kind: str, sha256: str) -> list[tuple[str, str]]:
    """(path, sha256) of every log the current rows of this sheet (charger and pot logs) or passive
    calibration (charger logs) name."""
    if kind == "passive":
        sql = ("SELECT DISTINCT charger_path, charger_sha256 FROM passive_calibrations WHERE source_sha256 = $1"
               " AND status = 'current' AND charger_path IS NOT NULL ORDER BY 1")
    else:
        sql = ("SELECT DISTINCT path, sha FROM (SELECT charger_path AS path, charger_sha256 AS sha FROM"
               " experiments_raw WHERE source_sha256 = $1 AND status = 'current' UNION ALL SELECT pot_path,"
               " pot_sha256 FROM experiments_raw WHERE source_sha256 = $1 AND status = 'current')"
               " WHERE path IS NOT NULL ORDER BY path")
    return [(r[0], r[1]) for r in wh.con.execute(sql, [sha256]).fetchall()]


def _fill_inputs_sha(wh: Warehouse) -> None:
    wh.con.execute(f"UPDATE experiments_raw SET inputs_sha256 = {_INPUTS_SHA} WHERE inputs_sha256 IS NULL")


def insert_raw_file(wh: Warehouse, *, path: str, sha256: str, kind: str, size: int, lines_total: int,
                    lines_damaged: int, version: int, experiment_id: str | None = None,
                    note: str | None = None) -> None:
    _insert_raw_files(wh, [[path, sha256, kind, size, lines_total, lines_damaged, version, experiment_id, note]])


def _insert_raw_files(wh: Warehouse, rows: list[list]) -> None:
    """Raw-file versions (`_RAW_FILE_COLUMNS` each), current, their ids given in this order."""
    if rows:
        wh.con.execute(
            f"INSERT INTO raw_files (status, {', '.join(_RAW_FILE_COLUMNS)}) VALUES"
            f" {_values_sql(len(rows), len(_RAW_FILE_COLUMNS) + 1)}", [v for r in rows for v in ["current", *r]])


def _damaged_table(line_no, reason, excerpt) -> pa.Table:
    return pa.table({
        "line_no": _arrow(np.asarray(line_no, dtype=np.int64)),
        "reason": _arrow(reason, pa.string()),
        "excerpt": _arrow(excerpt, pa.string()),
    })


def insert_damaged(wh: Warehouse, sha256: str, line_no: np.ndarray, reason: list[str] | np.ndarray,
                   excerpt: list[str]) -> None:
    """Damaged lines of one file; skipped when that file's lines are already recorded."""
    if len(line_no) == 0:
        return
    if wh.con.execute("SELECT 1 FROM damaged_lines WHERE sha256 = ? LIMIT 1", [sha256]).fetchone():
        return
    _insert_keyed(wh, "damaged_lines", [(sha256, _damaged_table(line_no, reason, excerpt))], key="sha256")


@dataclass
class NewFiles:
    """The rows of raw files new to the warehouse (never seen: no version, link or stored rows to look
    up), gathered and written together: one INSERT per table for a group of files rather than a dozen
    statements per file. `write` inside the transaction that holds them; files keep the order added."""

    raw_files: list[list] = field(default_factory=list)
    damaged: list[tuple[str, pa.Table]] = field(default_factory=list)
    pot_logs: list[tuple[str, str, PotLog]] = field(default_factory=list)
    charges: list[list] = field(default_factory=list)
    phases: list[tuple[str, pa.Table]] = field(default_factory=list)
    records: list[tuple[str, pa.Table | None]] = field(default_factory=list)

    def raw_file(self, *, path: str, sha256: str, kind: str, size: int, lines_total: int, lines_damaged: int,
                 experiment_id: str | None = None) -> None:
        """Version 1 of a file."""
        self.raw_files.append([path, sha256, kind, size, lines_total, lines_damaged, 1, experiment_id, None])

    def damaged_lines(self, sha256: str, line_no, reason, excerpt) -> None:
        if len(line_no):
            self.damaged.append((sha256, _damaged_table(line_no, reason, excerpt)))

    def pot_log(self, sha256: str, path: str, pot: PotLog) -> None:
        self.pot_logs.append((sha256, path, pot))

    def charge(self, sha256: str, path: str, charge: dict, phases: pa.Table, records: pa.Table | None) -> None:
        """A charger log's summary (as `insert_charge`), phases and records (as Arrow)."""
        self.charges.append(_charge_row(sha256, path, charge))
        self.phases.append((sha256, phases))
        self.records.append((sha256, records))

    def write(self, wh: Warehouse) -> None:
        """Every row gathered, then nothing is held any more."""
        _insert_raw_files(wh, self.raw_files)
        _insert_keyed(wh, "damaged_lines", self.damaged, key="sha256")
        _insert_pot_logs(wh, self.pot_logs)
        _insert_charges(wh, self.charges)
        _insert_keyed(wh, "charge_phases", self.phases)
        _insert_keyed(wh, "charger_records", self.records)
        self.__init__()


def pot_stored(wh: Warehouse, sha256: str) -> bool:
    return wh.con.execute("SELECT 1 FROM pot_logs WHERE source_sha256 = ? LIMIT 1", [sha256]).fetchone() is not None


def pot_experiment(wh: Warehouse, sha256: str) -> str | None:
    """The experiment id these pot-log bytes were stored for, if they are stored."""
    row = wh.con.execute("SELECT experiment_id FROM pot_logs WHERE source_sha256 = ? LIMIT 1", [sha256]).fetchone()
    return row[0] if row else None


def other_current_pot_log(wh: Warehouse, experiment_id: str, path: str, sha256: str) -> str | None:
    """The path of a different current pot log of this experiment under another path, if any."""
    row = wh.con.execute(
        "SELECT r.path FROM raw_files r JOIN pot_logs p ON p.source_sha256 = r.sha256"
        " WHERE r.kind = 'pot' AND r.status = 'current' AND r.path <> ? AND r.sha256 <> ? AND p.experiment_id = ?"
        " ORDER BY r.path LIMIT 1",
        [path, sha256, experiment_id],
    ).fetchone()
    return row[0] if row else None


def make_pot_current(wh: Warehouse, sha256: str) -> None:
    """Bytes stored before are current again: their pot-log row and jump detections come back."""
    wh.con.execute("UPDATE pot_logs SET status = 'current' WHERE source_sha256 = ?", [sha256])
    wh.con.execute("UPDATE jump_detections SET stale = FALSE WHERE source_sha256 = ? AND stale", [sha256])


_RAW_FILE_COLUMNS = ("path", "sha256", "kind", "bytes", "lines_total", "lines_damaged", "version", "experiment_id",
                     "note")
_POT_LOG_COLUMNS = ("source_sha256", "path", "experiment_id", "started", "rate_hz", "counts_per_m", "zero_counts",
                    "com_offset_m", "has_mode", "n_samples", "n_segments", "n_dropped_packets", "lines_total",
                    "lines_damaged", "header_lines")
_SAMPLE_DTYPES = {"pot_log_key": np.int32, "segment": np.int32, "seq": np.int32, "t_ms": np.int64,
                  "counts": np.int32, "mode": np.int16, "line_no": np.int32}
_SAMPLE_SCHEMA = pa.schema([(name, pa.from_numpy_dtype(dtype)) for name, dtype in _SAMPLE_DTYPES.items()])


def _values_sql(n_rows: int, n_columns: int) -> str:
    row = "(" + ", ".join("?" * n_columns) + ")"
    return ", ".join([row] * n_rows)


def _pot_log_row(sha256: str, path: str, pot: PotLog) -> list:
    h = pot.header
    return [sha256, path, h.experiment_id, h.started, h.rate_hz, h.counts_per_m, h.zero_counts, h.com_offset_m,
            h.has_mode, pot.n_samples, pot.n_segments, pot.n_dropped_packets, pot.lines_total, pot.lines_damaged,
            h.header_lines]


def _pot_samples(key: int, pot: PotLog) -> pa.Table:
    """One log's sample rows, each column made in its stored type from numpy (a Table.cast would load
    pyarrow.compute, a noticeable part of a one-log ingest)."""
    columns = {"pot_log_key": np.full(pot.n_samples, key), "segment": pot.segment, "seq": pot.seq, "t_ms": pot.t_ms,
               "counts": pot.counts, "mode": pot.mode, "line_no": pot.line_no}
    return pa.Table.from_arrays(
        [pa.nulls(pot.n_samples, f.type) if columns[f.name] is None
         else _arrow(np.asarray(columns[f.name], _SAMPLE_DTYPES[f.name])) for f in _SAMPLE_SCHEMA],
        schema=_SAMPLE_SCHEMA)


def _pot_segments(sha256: str, pot: PotLog) -> pa.Table:
    n_seg = pot.segment_offset_s.size if pot.n_samples else 0
    firsts = np.searchsorted(pot.segment, np.arange(n_seg))
    return pa.table({
        "source_sha256": _repeated(sha256, n_seg),
        "segment": _arrow(np.arange(n_seg, dtype=np.int32)),
        "offset_s": _arrow(np.asarray(pot.segment_offset_s[:n_seg], np.float64)),
        "first_line_no": _arrow(np.asarray(pot.line_no[firsts] if n_seg else np.array([], np.int32), np.int32)),
        "n_samples": _arrow(np.diff(np.append(firsts, pot.n_samples)).astype(np.int64)),
    })


def _pot_gaps(sha256: str, pot: PotLog) -> pa.Table:
    return pa.table({
        "source_sha256": _repeated(sha256, pot.gap_segment.size),
        "segment": _arrow(pot.gap_segment, pa.int32()), "t_before_s": _arrow(pot.gap_t_before_s, pa.float64()),
        "t_after_s": _arrow(pot.gap_t_after_s, pa.float64()),
        "missing_packets": _arrow(pot.gap_missing_packets, pa.int64()),
        "damaged_lines": _arrow(pot.gap_damaged_lines, pa.int64()),
    })


def _insert_pot_logs(wh: Warehouse, logs: list[tuple[str, str, PotLog]]) -> None:
    """Pot logs (SHA-256, path, parsed log) in order: their header rows, their keys (the next numbers, in
    this order), their segments, every sample (Arrow, one INSERT for all of them, keyed by the log's
    small integer key rather than its SHA-256), their gaps."""
    if not logs:
        return
    con = wh.con
    con.execute(f"INSERT INTO pot_logs ({', '.join(_POT_LOG_COLUMNS)}) VALUES"
                f" {_values_sql(len(logs), len(_POT_LOG_COLUMNS))}",
                [v for sha256, path, pot in logs for v in _pot_log_row(sha256, path, pot)])
    first = int(con.execute("SELECT coalesce(max(pot_log_key), 0) + 1 FROM pot_log_keys").fetchone()[0])
    con.execute(f"INSERT INTO pot_log_keys VALUES {_values_sql(len(logs), 2)}",
                [v for i, (sha256, _, _) in enumerate(logs) for v in (first + i, sha256)])
    samples = pa.concat_tables([_pot_samples(first + i, pot) for i, (_, _, pot) in enumerate(logs)])
    segments = pa.concat_tables([_pot_segments(sha256, pot) for sha256, _, pot in logs])
    gaps = pa.concat_tables([_pot_gaps(sha256, pot) for sha256, _, pot in logs])
    with wh.registered("_pot_samples", samples), wh.registered("_pot_segments", segments), \
            wh.registered("_pot_gaps", gaps):
        con.execute(f"INSERT INTO pot_sample_rows SELECT {', '.join(_SAMPLE_SCHEMA.names)} FROM _pot_samples")
        con.execute("INSERT INTO pot_segments SELECT source_sha256, segment, offset_s, first_line_no, n_samples"
                    " FROM _pot_segments")
        con.execute("INSERT INTO pot_gaps SELECT source_sha256, segment, t_before_s, t_after_s, missing_packets,"
                    " damaged_lines FROM _pot_gaps")


def insert_pot_log(wh: Warehouse, sha256: str, path: str, pot: PotLog) -> None:
    """One pot log: its header row, its key, its segments, every sample, its gaps."""
    _insert_pot_logs(wh, [(sha256, path, pot)])


def current_pot_log(wh: Warehouse, path: str) -> dict | None:
    row = wh.query_df("SELECT * FROM pot_logs WHERE path = ? AND status = 'current' LIMIT 1", [path])
    return None if row.empty else row.iloc[0].to_dict()


_CHARGE_COLUMNS = ("format", "model", "channel", "cell_slots", "n_records", "n_runs", "n_charge_phases",
                   "charge_start_mah", "charge_end_mah", "charged_mah", "end_voltage_v", "charge_status",
                   "counter_mah", "integrated_mah", "flag_reason", "discharge_evidence")


def insert_charge(wh: Warehouse, sha256: str, path: str, charge: dict) -> None:
    """One charger log's summary with its cross-check (its records go to `charger_records`, its phases to
    `charge_phases`)."""
    if wh.con.execute("SELECT 1 FROM charges WHERE source_sha256 = ? AND path = ? AND status = 'current'",
                      [sha256, path]).fetchone():
        return
    _insert_charges(wh, [_charge_row(sha256, path, charge)])


def _charge_row(sha256: str, path: str, charge: dict) -> list:
    return [sha256, path] + [charge[c] for c in _CHARGE_COLUMNS]


def _insert_charges(wh: Warehouse, rows: list[list]) -> None:
    """Charger-log summaries (`_charge_row` each), one INSERT."""
    if rows:
        wh.con.execute(f"INSERT INTO charges (source_sha256, path, {', '.join(_CHARGE_COLUMNS)}) VALUES"
                       f" {_values_sql(len(rows), len(_CHARGE_COLUMNS) + 2)}", [v for row in rows for v in row])


def add_charge_flag(wh: Warehouse, sha256: str, reason: str) -> None:
    """Add a reason to the flag of a current charge (once: a reason already there is not repeated)."""
    wh.con.execute(
        "UPDATE charges SET flag_reason = CASE WHEN flag_reason IS NULL THEN ? ELSE flag_reason || '; ' || ? END"
        " WHERE source_sha256 = ? AND status = 'current' AND (flag_reason IS NULL OR strpos(flag_reason, ?) = 0)",
        [reason, reason, sha256, reason],
    )


def current_charge_flags(wh: Warehouse, shas: list[str]) -> pd.DataFrame:
    """path, flag_reason, counter_mah, integrated_mah, the decision in force and whether a current sheet
    row or calibration point names it (`in_use`) of these current charges."""
    return wh.query_df(
        "SELECT charger_sha256, path, flag_reason, counter_mah, integrated_mah, decision, in_use FROM charge_review"
        " WHERE charger_sha256 IN (SELECT unnest(?::TEXT[])) ORDER BY path", [list(shas)])


def insert_charge_phases(wh: Warehouse, sha256: str, phases: pa.Table) -> None:
    """The phases of one charger log (Arrow, one INSERT); bytes already stored are made current again."""
    if wh.con.execute("SELECT 1 FROM charge_phases WHERE source_sha256 = ? LIMIT 1", [sha256]).fetchone():
        wh.con.execute("UPDATE charge_phases SET status = 'current' WHERE source_sha256 = ? AND status <> 'current'",
                       [sha256])
        return
    _insert_keyed(wh, "charge_phases", [(sha256, phases)])


def insert_charger_records(wh: Warehouse, sha256: str, records: pa.Table | None) -> None:
    """Every good record of one charger log (Arrow, one INSERT); bytes already stored are made current again."""
    if wh.con.execute("SELECT 1 FROM charger_records WHERE source_sha256 = ? LIMIT 1", [sha256]).fetchone():
        wh.con.execute("UPDATE charger_records SET status = 'current' WHERE source_sha256 = ? AND status <> 'current'",
                       [sha256])
        return
    _insert_keyed(wh, "charger_records", [(sha256, records)])


def _insert_keyed(wh: Warehouse, table: str, parts: list[tuple[str, pa.Table | None]],
                  key: str = "source_sha256") -> None:
    """Rows of several files into `table` (one INSERT), each file's rows keyed by its SHA-256 in column
    `key`, in the order given; the Arrow tables' columns are the table's columns by name."""
    parts = [(sha256, t) for sha256, t in parts if t is not None and t.num_rows]
    if not parts:
        return
    names = parts[0][1].schema.names
    rows = pa.concat_tables([t.append_column(key, _repeated(sha256, t.num_rows)) for sha256, t in parts])
    with wh.registered("_keyed_rows", rows) as con:
        con.execute(f"INSERT INTO {table} ({key}, {', '.join(names)}) SELECT {key}, {', '.join(names)}"
                    " FROM _keyed_rows")


def insert_passive(wh: Warehouse, sha256: str, paths: list[str], fit: dict, points: pd.DataFrame) -> None:
    """The fit of one calibration file's bytes, once for each path they are current under, and its
    points once (the points, like a charger log's records, belong to the bytes)."""
    cols = ["a_mah", "b_mah_per_min", "r_squared", "se_a", "se_b", "n", "duration_min", "predicted_mah",
            "pi_low", "pi_high", "protocol_id"]
    for path in paths:
        wh.con.execute(f"INSERT INTO passive_fits (source_sha256, path, {', '.join(cols)})"
                       f" VALUES ({', '.join('?' * (len(cols) + 2))})", [sha256, path] + [fit[c] for c in cols])
    frame = points[["line_no", "date", "duration_min", "charged_mah", "charger_path", "charger_sha256", "notes",
                    "excluded_reason"]]
    with wh.registered("_points", frame) as con:
        con.execute(
            "INSERT INTO passive_calibrations (source_sha256, line_no, date, duration_min, charged_mah,"
            " charger_path, charger_sha256, notes, status, excluded_reason)"
            " SELECT ?, line_no, CAST(date AS DATE), duration_min, charged_mah,"
            " charger_path, charger_sha256, notes, 'current', excluded_reason FROM _points",
            [sha256],
        )


def current_paths_with(wh: Warehouse, kind: str, sha256: str) -> list[str]:
    """Paths under which these bytes of this kind are current."""
    return [r[0] for r in wh.con.execute(
        "SELECT DISTINCT path FROM raw_files WHERE kind = ? AND sha256 = ? AND status = 'current' ORDER BY 1",
        [kind, sha256]).fetchall()]


_EXPERIMENT_COLS = [
    "line_no", "experiment_id", "run", "date", "starts", "jumps", "duration_min", "sheet_charged_mah",
    "charger_path", "charger_sha256", "pot_path", "pot_sha256", "rail_ok", "oiled", "notes", "unplanned",
    "plan_id", "day", "slot", "condition_id", "protocol_id", "conversion_voltage_v", "storage_voltage_v",
    "end_voltage_tolerance_v",
]


def insert_experiments(wh: Warehouse, sha256: str, sheet_path: str, rows: pd.DataFrame) -> None:
    frame = rows[_EXPERIMENT_COLS].copy()
    with wh.registered("_experiments", frame) as con:
        con.execute(
            f"INSERT INTO experiments_raw (source_sha256, sheet_path, ingested_at, {', '.join(_EXPERIMENT_COLS)})"
            f" SELECT ?, ?, now(), {', '.join(_EXPERIMENT_COLS)} FROM _experiments",
            [sha256, sheet_path],
        )
    _fill_inputs_sha(wh)


def experiments_snapshot(wh: Warehouse) -> dict[tuple[str, int], dict]:
    """The `experiments` view as it stands, run by run (experiment id, run) -> row (to tell what an ingest
    changed); without a current sheet row it is empty, known without planning the view (an ingest of
    logs before their sheet)."""
    if not wh.con.execute("SELECT 1 FROM experiments_raw WHERE status = 'current' LIMIT 1").fetchone():
        return {}
    cur = wh.con.execute("SELECT * FROM experiments ORDER BY experiment_id, run")
    names = [d[0] for d in cur.description]
    rows = (dict(zip(names, r)) for r in cur.fetchall())
    return {(r["experiment_id"], r["run"]): r for r in rows}


_OTHER_SHEETS = ("WITH sheets AS (SELECT sha256, min(path) AS path FROM raw_files"
                 " WHERE kind = 'sheet' AND status = 'current' AND path <> ? GROUP BY sha256)")


def sheet_plan_ids(wh: Warehouse, path: str, sha256: str) -> set[str]:
    """The plans the current rows of this sheet path, or of these sheet bytes under any path, were
    recorded against."""
    rows = wh.con.execute(
        "SELECT DISTINCT e.plan_id FROM experiments_raw e JOIN raw_files f ON f.sha256 = e.source_sha256"
        " WHERE f.kind = 'sheet' AND f.status = 'current' AND (f.path = ? OR f.sha256 = ?)"
        " AND e.status = 'current' AND e.plan_id IS NOT NULL",
        [path, sha256],
    ).fetchall()
    return {r[0] for r in rows}


def runs_of_other_designs(wh: Warehouse, exclude_path: str, versions: list[str]) -> dict[str, tuple[str, str, int]]:
    """Experiment id -> (protocol version, sheet path, line) of the current runs of the current sheets other
    than this path recorded under a protocol version not in `versions` (another design's study)."""
    rows = wh.con.execute(
        f"{_OTHER_SHEETS} SELECT e.experiment_id, coalesce(p.protocol_id, e.protocol_id), s.path, e.line_no"
        " FROM experiments_raw e JOIN sheets s ON s.sha256 = e.source_sha256 LEFT JOIN plans p USING (plan_id)"
        " WHERE e.status = 'current' AND NOT list_contains(?, coalesce(p.protocol_id, e.protocol_id))"
        " ORDER BY s.path, e.line_no",
        [exclude_path, versions],
    ).fetchall()
    found: dict[str, tuple[str, str, int]] = {}
    for exp, pid, path, line in rows:
        found.setdefault(exp, (pid, path, int(line)))
    return found


def runs_so_far(wh: Warehouse, exclude_path: str) -> dict[str, int]:
    """Runs per experiment id in the current sheets other than this path (to number repeats)."""
    rows = wh.con.execute(
        f"{_OTHER_SHEETS} SELECT e.experiment_id, count(*) FROM experiments_raw e"
        " JOIN sheets s ON s.sha256 = e.source_sha256 WHERE e.status = 'current' GROUP BY 1",
        [exclude_path],
    ).fetchall()
    return {r[0]: int(r[1]) for r in rows}


def other_sheet_runs(wh: Warehouse, exclude_path: str) -> pd.DataFrame:
    """Current experiment rows of the current sheets other than this path, with the sheet's path and the
    SHA-256 of the charger log that backs each row now."""
    return wh.query_df(
        f"{_OTHER_SHEETS} SELECT s.path AS sheet_path, e.line_no, e.experiment_id, e.date, e.sheet_charged_mah,"
        " e.charger_path, coalesce(c.source_sha256, e.charger_sha256) AS charger_sha256, e.pot_sha256,"
        " e.starts, e.jumps, e.duration_min FROM experiments_raw e JOIN sheets s ON s.sha256 = e.source_sha256"
        " LEFT JOIN charges c ON c.path = e.charger_path AND c.status = 'current'"
        " WHERE e.status = 'current' ORDER BY s.path, e.line_no",
        [exclude_path],
    )


def conditions_frame(wh: Warehouse, protocol_id: str | None = None) -> pd.DataFrame:
    if protocol_id is None:
        return wh.query_df("SELECT * FROM conditions")
    return wh.query_df("SELECT * FROM conditions WHERE protocol_id = ?", [protocol_id])


def raw_file_versions(wh: Warehouse, path: str | None = None) -> pd.DataFrame:
    if path is None:
        return wh.query_df("SELECT * FROM raw_files ORDER BY raw_file_id")
    return wh.query_df("SELECT * FROM raw_files WHERE path = ? ORDER BY version", [path])
