"""Storage for the jumps stage: reading ingested pot logs, writing detections and review decisions."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import datetime

import numpy as np
import pandas as pd

from hopstudy.errors import HopstudyError
from hopstudy.store.db import Warehouse

_DETECTION_COLUMNS = (
    "jump_id", "experiment_id", "jump_index", "source_sha256", "signal_sha256", "segment", "first_line_no",
    "last_line_no", "n_window_samples", "t_release_s", "t_touchdown_s", "t_bottom_s", "t_liftoff_s",
    "t_apex_s", "t_catch_s", "release_m", "touchdown_m", "bottom_m", "liftoff_m", "apex_m", "flight_s",
    "stance_s", "touchdown_speed_m_per_s", "rise_m", "ballistic_rise_m", "apex_fit_rms_m", "auto_flags",
    "expected_jumps", "note", "segmentation_key",
)


def has_pot_tables(wh: Warehouse) -> bool:
    return all(wh.has_relation(t) for t in ("raw_files", "pot_logs", "pot_samples", "pot_gaps"))


def current_pot_logs(wh: Warehouse) -> pd.DataFrame:
    """The pot logs whose raw file version is current: source_sha256, path, experiment_id, n_samples."""
    if not has_pot_tables(wh):
        return pd.DataFrame(columns=["source_sha256", "path", "experiment_id", "n_samples"])
    return wh.query_df(
        "SELECT DISTINCT p.source_sha256, p.path, p.experiment_id, p.n_samples FROM pot_logs p"
        " JOIN raw_files r ON r.sha256 = p.source_sha256 AND r.kind = 'pot'"
        " WHERE r.status = 'current' ORDER BY p.experiment_id, p.path"
    )


def pot_trace(wh: Warehouse, source_sha256: str, t_from_s: float | None = None,
              t_to_s: float | None = None) -> dict[str, np.ndarray]:
    """Samples of one pot log in time order (optionally a time range) as numpy arrays:
    t_s, com_m, segment, t_ms, counts, line_no."""
    calibration = pot_calibrations(wh, source_sha256).get(source_sha256)
    trace, _ = _read_trace(wh.con, pot_log_keys(wh, source_sha256).get(source_sha256), calibration,
                           segment_offsets(wh, source_sha256).get(source_sha256))
    if t_from_s is not None:
        keep = (trace["t_s"] >= t_from_s) & (trace["t_s"] <= t_to_s)
        trace = {k: v[keep] for k, v in trace.items()}
    return trace


def pot_traces(wh: Warehouse, source_sha256s: list[str]) -> Iterator[tuple[str, dict[str, np.ndarray], float]]:
    """Per pot log in turn: its SHA-256, its samples as `pot_trace` gives them, and the centre-of-mass
    offset the samples carry (com_m - height_m of the log's first stored sample). Read from the stored
    rows with one prepared query per log, `t_s` and `com_m` worked out here from the log's header and
    segment offsets exactly as the `pot_samples` view does, without its joins. Outside a transaction
    the next log is read on a second connection while the caller works on the current one."""
    from concurrent.futures import ThreadPoolExecutor

    calibrations = pot_calibrations(wh)
    offsets = segment_offsets(wh)
    keys = pot_log_keys(wh)
    if wh.in_transaction or len(source_sha256s) < 2:
        for sha in source_sha256s:
            yield sha, *_read_trace(wh.con, keys.get(sha), calibrations.get(sha), offsets.get(sha))
        return
    reader = wh.con.cursor()
    try:
        with ThreadPoolExecutor(max_workers=1) as pool:
            def read(sha: str):
                return _read_trace(reader, keys.get(sha), calibrations.get(sha), offsets.get(sha))

            ahead = pool.submit(read, source_sha256s[0])
            for k, sha in enumerate(source_sha256s):
                trace, com_offset_m = ahead.result()
                if k + 1 < len(source_sha256s):
                    ahead = pool.submit(read, source_sha256s[k + 1])
                yield sha, trace, com_offset_m
    finally:
        reader.close()


def _one_log_or_all(source_sha256: str | None) -> tuple[str, list]:
    """The WHERE clause and parameters of a per-log lookup: one log's rows, or every log's."""
    return ("WHERE source_sha256 = ?", [source_sha256]) if source_sha256 is not None else ("", [])


def pot_calibrations(wh: Warehouse, source_sha256: str | None = None) -> dict[str, tuple[float, float, float]]:
    """source_sha256 -> (zero_counts, counts_per_m, com_offset_m) from the pot-log headers (one log or all)."""
    where, params = _one_log_or_all(source_sha256)
    rows = wh.con.execute(
        "SELECT DISTINCT ON (source_sha256) source_sha256, zero_counts, counts_per_m, com_offset_m"
        f" FROM pot_logs {where}", params).fetchall()
    return {r[0]: (float(r[1]), float(r[2]), float(r[3])) for r in rows}


def pot_log_keys(wh: Warehouse, source_sha256: str | None = None) -> dict[str, int]:
    """source_sha256 -> the small integer key its stored samples carry (one log or all)."""
    where, params = _one_log_or_all(source_sha256)
    return {sha: int(key) for sha, key in wh.con.execute(
        f"SELECT source_sha256, pot_log_key FROM pot_log_keys {where}", params).fetchall()}


def segment_offsets(wh: Warehouse, source_sha256: str | None = None) -> dict[str, dict[int, float]]:
    """source_sha256 -> {segment: offset_s} (t_s = t_ms / 1000 + offset_s), one log or all."""
    where, params = _one_log_or_all(source_sha256)
    out: dict[str, dict[int, float]] = {}
    for sha, segment, offset in wh.con.execute(
            f"SELECT source_sha256, segment, offset_s FROM pot_segments {where}", params).fetchall():
        out.setdefault(sha, {})[int(segment)] = float(offset)
    return out


def _read_trace(con, pot_log_key: int | None, calibration: tuple[float, float, float] | None,
                offsets: dict[int, float] | None) -> tuple[dict[str, np.ndarray], float]:
    """One log's stored rows (by its key) with `t_s` and `com_m` added, in time order, and the
    centre-of-mass offset its first stored sample carries (0 for a log without samples)."""
    table = con.sql("SELECT segment, t_ms, counts, line_no FROM pot_sample_rows WHERE pot_log_key = ?",
                    params=[-1 if pot_log_key is None else pot_log_key]).to_arrow_table()
    raw = {name: table.column(name).to_numpy() for name in ("segment", "t_ms", "counts", "line_no")}
    if calibration is None or not offsets:
        raw = {k: v[:0] for k, v in raw.items()}
        zero, per_m, com_offset = 0.0, 1.0, 0.0
    else:
        zero, per_m, com_offset = calibration
    seg = raw["segment"]
    known = np.array(sorted(offsets or {}), dtype=np.int64)
    slot = np.searchsorted(known, seg)
    found = slot < known.size
    found[found] = known[slot[found]] == seg[found]
    if not found.all():
        raw = {k: v[found] for k, v in raw.items()}
        seg, slot = raw["segment"], slot[found]
    offset_s = np.array([offsets[int(k)] for k in known], dtype=np.float64) if known.size else np.zeros(0)
    t = raw["t_ms"].astype(np.float64) / 1000.0 + offset_s[slot]
    height = (raw["counts"].astype(np.float64) - zero) / per_m
    com = height + com_offset
    out = {"t_s": t, "com_m": com, "segment": seg, "t_ms": raw["t_ms"], "counts": raw["counts"],
           "line_no": raw["line_no"]}
    in_order = bool(np.all(np.diff(seg) >= 0) and np.all((np.diff(t) > 0) | (np.diff(seg) > 0)))
    if not in_order:
        order = np.lexsort((t, seg))
        out = {k: v[order] for k, v in out.items()}
    return out, float(com[0] - height[0]) if com.size else 0.0


def pot_gaps(wh: Warehouse, source_sha256s: list[str]) -> dict[str, dict[str, np.ndarray]]:
    """Dropped-packet gaps of each pot log named, in time order (empty arrays for a log without gaps);
    `damaged_lines` is 0 where the ingest does not say. One query for all."""
    damaged = "damaged_lines" if "damaged_lines" in wh.columns("pot_gaps") else "0"
    found: dict[str, tuple[list, list, list]] = {sha: ([], [], []) for sha in source_sha256s}
    for sha, *values in wh.con.execute(
            f"SELECT source_sha256, t_before_s, t_after_s, {damaged} FROM pot_gaps ORDER BY source_sha256, t_before_s"
    ).fetchall():
        for column, value in zip(found.get(sha, ()), values):
            column.append(value)
    return {sha: {"t_before_s": np.array(before, dtype=np.float64), "t_after_s": np.array(after, dtype=np.float64),
                  "damaged_lines": np.array(lines, dtype=np.int64)}
            for sha, (before, after, lines) in found.items()}


def experiment_protocol_ids(wh: Warehouse) -> dict[str, str]:
    """experiment_id -> protocol_id, from the experiment sheets when they are ingested."""
    if not (wh.has_relation("experiments_raw") and "protocol_id" in wh.columns("experiments_raw")):
        return {}
    rows = wh.con.execute(
        "SELECT experiment_id, min(protocol_id) FROM experiments_raw WHERE protocol_id IS NOT NULL"
        " AND status = 'current' GROUP BY experiment_id"
    ).fetchall()
    return {e: p for e, p in rows}


def segmentation_keys(wh: Warehouse) -> dict[str, str]:
    """source_sha256 -> the key its current detections were made with (logs without detections absent)."""
    if "segmentation_key" not in wh.columns("jump_detections"):
        return {}
    return {r[0]: r[1] for r in wh.con.execute(
        "SELECT source_sha256, min(segmentation_key) FROM jump_detections WHERE NOT stale"
        " GROUP BY source_sha256 HAVING count(DISTINCT segmentation_key) = 1 AND count(segmentation_key) = count(*)"
    ).fetchall()}


def detection_counts(wh: Warehouse) -> dict[str, tuple[int, int]]:
    """source_sha256 -> (jumps, flagged) among the current detections of every pot log that has some."""
    return {sha: (int(n), int(flagged)) for sha, n, flagged in wh.con.execute(
        "SELECT source_sha256, count(*), count(*) FILTER (WHERE auto_flags <> '') FROM jump_detections"
        " WHERE NOT stale GROUP BY source_sha256").fetchall()}


def decided_jump_ids(wh: Warehouse) -> set[str]:
    """Jumps of the `jumps` view with a decision in force (accepted or rejected)."""
    if not wh.has_relation("jumps"):
        return set()
    return {r[0] for r in wh.con.execute("SELECT jump_id FROM jumps WHERE decision <> 'pending'").fetchall()}


def mark_stale_detections(wh: Warehouse, current_sha256: list[str]) -> int:
    """Mark detections of pot-log versions that are no longer current; returns how many changed."""
    with wh.transaction() as con:
        con.execute("CREATE OR REPLACE TEMP TABLE current_pot (sha TEXT)")
        if current_sha256:
            con.executemany("INSERT INTO current_pot VALUES (?)", [[s] for s in current_sha256])
        n = con.execute(
            "UPDATE jump_detections SET stale = TRUE"
            " WHERE NOT stale AND source_sha256 NOT IN (SELECT sha FROM current_pot)"
        ).fetchone()[0]
        con.execute("DROP TABLE current_pot")
    return int(n)


def replace_detections(wh: Warehouse, source_sha256s: list[str], detections: pd.DataFrame) -> None:
    """Store the detections of these pot-log versions (`detections` holds them all), replacing any earlier
    run on the same bytes (a log without jumps keeps none): one transaction, one DELETE and one INSERT;
    NaN is stored as NULL."""
    import pyarrow as pa

    if not source_sha256s:
        return
    rows = pa.Table.from_pandas(detections.loc[:, list(_DETECTION_COLUMNS)], preserve_index=False)
    logs = pa.table({"source_sha256": pa.array(list(source_sha256s), pa.string())})
    with wh.transaction() as con, wh.registered("replaced_logs", logs):
        con.execute("DELETE FROM jump_detections WHERE source_sha256 IN (SELECT source_sha256 FROM replaced_logs)"
                    ).fetchall()
        if rows.num_rows:
            with wh.registered("new_detections", rows):
                con.execute(
                    f"INSERT INTO jump_detections ({', '.join(_DETECTION_COLUMNS)})"
                    f" SELECT {', '.join(_DETECTION_COLUMNS)} FROM new_detections"
                ).fetchall()


def _require_jumps(wh: Warehouse) -> None:
    if not wh.has_relation("jumps"):
        raise HopstudyError(f"{wh.path}: no jumps in this warehouse yet (run `hopstudy jumps`)")


def jumps_frame(wh: Warehouse, experiment_id: str | None = None) -> pd.DataFrame:
    """The `jumps` view (or one experiment's rows of it), pending jumps first, then the decided
    ones, each in experiment/jump order."""
    _require_jumps(wh)
    where, params = ("WHERE experiment_id = ?", [experiment_id]) if experiment_id is not None else ("", [])
    return wh.query_df(
        f"SELECT * FROM jumps {where} ORDER BY decision <> 'pending', experiment_id, jump_index", params
    )


def decision_counts(wh: Warehouse) -> dict[str, int]:
    """How many current jumps each decision in force has ('pending', 'accepted', 'rejected')."""
    _require_jumps(wh)
    return {d: int(n) for d, n in wh.con.execute("SELECT decision, count(*) FROM jumps GROUP BY decision").fetchall()}


def jump_row(wh: Warehouse, jump_id: str) -> dict | None:
    """One current jump from the `jumps` view, or None."""
    _require_jumps(wh)
    frame = wh.query_df("SELECT * FROM jumps WHERE jump_id = ?", [jump_id])
    return None if frame.empty else frame.iloc[0].to_dict()


def insert_decisions(wh: Warehouse, rows: list[dict], decided_at: datetime) -> int:
    """Append decisions (jump_id, signal_sha256, decision, reason, decided_by, method), all in one
    transaction and one bulk insert (a whole study's jumps at once stays well under a second)."""
    if not rows:
        return 0
    frame = pd.DataFrame({
        "jump_id": [r["jump_id"] for r in rows], "signal_sha256": [r["signal_sha256"] for r in rows],
        "decision": [r["decision"] for r in rows], "reason": [r.get("reason") for r in rows],
        "decided_by": [r["decided_by"] for r in rows], "method": [r["method"] for r in rows],
    }).astype(object)
    with wh.transaction() as con, wh.registered("new_decisions", frame):
        con.execute(
            "INSERT INTO review_decisions (jump_id, signal_sha256, decision, reason, decided_by, decided_at, method)"
            " SELECT jump_id, signal_sha256, decision, reason, decided_by, ?::TIMESTAMPTZ, method FROM new_decisions"
            " ORDER BY jump_id", [decided_at]).fetchall()
    return len(rows)


def review_ids(wh: Warehouse) -> pd.DataFrame:
    """jump_id, experiment_id of every current jump (what naming jumps and experiments needs)."""
    _require_jumps(wh)
    return wh.query_df("SELECT jump_id, experiment_id FROM jump_detections WHERE NOT stale"
                       " ORDER BY experiment_id, jump_index")


def decide_in_bulk(wh: Warehouse, jump_ids: list[str], experiment_ids: list[str], decision: str,
                   reason: str | None, decided_by: str, method: str, decided_at: datetime) -> tuple[int, int]:
    """Append one decision for every current jump named (by id, or all of an experiment's), on the
    signal it has now, in one statement. A `reset` skips jumps already pending. Returns (written,
    skipped as already pending)."""
    names = pd.DataFrame({"name": list(jump_ids) + list(experiment_ids),
                          "is_experiment": [False] * len(jump_ids) + [True] * len(experiment_ids)})
    source = "jumps" if decision == "reset" else "jump_detections"
    live = "" if decision == "reset" else " AND NOT d.stale"
    with wh.transaction() as con, wh.registered("named_targets", names):
        con.execute(
            "CREATE OR REPLACE TEMP TABLE decided_targets AS"
            f" SELECT DISTINCT d.jump_id, d.signal_sha256{', d.decision' if decision == 'reset' else ''}"
            f" FROM {source} d WHERE (d.experiment_id IN (SELECT name FROM named_targets WHERE is_experiment)"
            f" OR d.jump_id IN (SELECT name FROM named_targets WHERE NOT is_experiment)){live}")
        skipped = 0
        if decision == "reset":
            skipped = con.execute("SELECT count(*) FROM decided_targets WHERE decision = 'pending'").fetchone()[0]
            con.execute("DELETE FROM decided_targets WHERE decision = 'pending'")
        written = con.execute(
            "INSERT INTO review_decisions (jump_id, signal_sha256, decision, reason, decided_by, decided_at, method)"
            " SELECT jump_id, signal_sha256, ?, ?, ?, ?, ? FROM decided_targets ORDER BY jump_id",
            [decision, reason, decided_by, decided_at, method]).fetchone()[0]
        con.execute("DROP TABLE decided_targets")
    return int(written), int(skipped)


def experiment_days(wh: Warehouse) -> dict[str, tuple[int | None, str | None]]:
    """experiment_id -> (planned day, run date) from the current sheet rows, where ingested."""
    if not wh.has_relation("experiments_raw"):
        return {}
    rows = wh.con.execute(
        "SELECT experiment_id, min(day), min(date)::TEXT FROM experiments_raw WHERE status = 'current'"
        " GROUP BY experiment_id"
    ).fetchall()
    return {e: (None if d is None else int(d), date) for e, d, date in rows}


def sheet_jump_counts(wh: Warehouse) -> tuple[dict[str, int], dict[str, int]]:
    """Jumps the experiment sheet says were performed, from its current rows: by the pot log's
    SHA-256 the row names, and by experiment id (a repeated experiment: its latest run's)."""
    if not (wh.has_relation("experiments_raw") and "jumps" in wh.columns("experiments_raw")):
        return {}, {}
    by_pot = {s: int(n) for s, n in wh.con.execute(
        "SELECT pot_sha256, arg_max(jumps, run) FROM experiments_raw WHERE status = 'current'"
        " AND pot_sha256 IS NOT NULL GROUP BY pot_sha256").fetchall()}
    by_experiment = {e: int(n) for e, n in wh.con.execute(
        "SELECT experiment_id, arg_max(jumps, run) FROM experiments_raw WHERE status = 'current'"
        " GROUP BY experiment_id").fetchall()}
    return by_pot, by_experiment


def accept_pending_unflagged(wh: Warehouse, reason: str, decided_by: str, method: str,
                             decided_at: datetime) -> list[str]:
    """Append an acceptance for every pending jump without an automatic flag, on the signal it has now,
    in one INSERT ... SELECT; returns their ids in experiment/jump order."""
    with wh.transaction() as con:
        con.execute("CREATE OR REPLACE TEMP TABLE unflagged_targets AS SELECT jump_id, signal_sha256, experiment_id,"
                    " jump_index FROM jumps WHERE decision = 'pending' AND auto_flags = ''")
        con.execute(
            "INSERT INTO review_decisions (jump_id, signal_sha256, decision, reason, decided_by, decided_at, method)"
            " SELECT jump_id, signal_sha256, 'accepted', ?, ?, ?::TIMESTAMPTZ, ? FROM unflagged_targets ORDER BY jump_id",
            [reason, decided_by, decided_at, method]).fetchall()
        ids = [r[0] for r in con.execute(
            "SELECT jump_id FROM unflagged_targets ORDER BY experiment_id, jump_index").fetchall()]
        con.execute("DROP TABLE unflagged_targets")
    return ids


def decision_history(wh: Warehouse, jump_id: str) -> pd.DataFrame:
    """Every decision ever made on a jump id, oldest first (including those on older signals)."""
    return wh.query_df(
        "SELECT decision_id, jump_id, signal_sha256, decision, reason, decided_by, decided_at, method"
        " FROM review_decisions WHERE jump_id = ? ORDER BY decided_at, decision_id", [jump_id]
    )
