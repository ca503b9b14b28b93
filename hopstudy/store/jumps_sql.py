"""Storage for the jumps stage: reading ingested pot logs, writing detections and review decisions."""

from __future__ import annotations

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
    where, params = "source_sha256 = ?", [source_sha256]
    if t_from_s is not None:
        where += " AND t_s >= ? AND t_s <= ?"
        params += [t_from_s, t_to_s]
    out = wh.con.execute(
        f"SELECT t_s, com_m, segment, t_ms, counts, line_no FROM pot_samples WHERE {where}", params
    ).fetchnumpy()
    out = {k: np.asarray(v) for k, v in out.items()}
    seg, t = out["segment"], out["t_s"]
    in_order = bool(np.all(np.diff(seg) >= 0) and np.all((np.diff(t) > 0) | (np.diff(seg) > 0)))
    if not in_order:
        order = np.lexsort((t, seg))
        out = {k: v[order] for k, v in out.items()}
    return out


def com_offset_m(wh: Warehouse, source_sha256: str) -> float:
    """The header's centre-of-mass offset, as the ingested samples carry it (com_m - height_m)."""
    row = wh.con.execute(
        "SELECT com_m - height_m FROM pot_samples WHERE source_sha256 = ? LIMIT 1", [source_sha256]
    ).fetchall()
    return float(row[0][0]) if row else 0.0


def pot_gaps(wh: Warehouse, source_sha256: str) -> dict[str, np.ndarray]:
    """Dropped-packet gaps of one pot log; `damaged_lines` is 0 where the ingest does not say."""
    damaged = "damaged_lines" if "damaged_lines" in wh.columns("pot_gaps") else "0"
    return wh.con.execute(
        f"SELECT t_before_s, t_after_s, {damaged} AS damaged_lines FROM pot_gaps"
        " WHERE source_sha256 = ? ORDER BY t_before_s", [source_sha256]
    ).fetchnumpy()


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


def detection_counts(wh: Warehouse, source_sha256: str) -> tuple[int, int]:
    """(jumps, flagged) among the current detections of one pot log."""
    n, flagged = wh.con.execute(
        "SELECT count(*), count(*) FILTER (WHERE auto_flags <> '') FROM jump_detections"
        " WHERE source_sha256 = ? AND NOT stale", [source_sha256]).fetchone()
    return int(n), int(flagged)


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


def replace_detections(wh: Warehouse, source_sha256: str, detections: pd.DataFrame) -> None:
    """Store the detections of one pot-log version, replacing any earlier run on the same bytes."""
    frame = detections.loc[:, list(_DETECTION_COLUMNS)].astype(object)
    frame = frame.where(pd.notna(frame), None)
    with wh.transaction() as con:
        con.execute("DELETE FROM jump_detections WHERE source_sha256 = ?", [source_sha256]).fetchall()
        if len(frame):
            with wh.registered("new_detections", frame):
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


def pending_unflagged(wh: Warehouse) -> pd.DataFrame:
    """Pending jumps with no automatic flag: jump_id, signal_sha256."""
    return wh.query_df(
        "SELECT jump_id, signal_sha256 FROM jumps WHERE decision = 'pending' AND auto_flags = ''"
        " ORDER BY experiment_id, jump_index"
    )


def decision_history(wh: Warehouse, jump_id: str) -> pd.DataFrame:
    """Every decision ever made on a jump id, oldest first (including those on older signals)."""
    return wh.query_df(
        "SELECT decision_id, jump_id, signal_sha256, decision, reason, decided_by, decided_at, method"
        " FROM review_decisions WHERE jump_id = ? ORDER BY decided_at, decision_id", [jump_id]
    )
