"""Storage of the analysis stage: reading its inputs, fingerprinting them, writing result tables.

Inputs are the contract views `experiments` and `jumps`, the `conditions` table and the simulator's
`predictions`. The fingerprint (input hash) is the SHA-256 of every input row, rendered as text and
sorted, so any changed id, value or decision changes it and the stored results become stale.
"""

from __future__ import annotations

import hashlib
import json
from typing import TYPE_CHECKING

from hopstudy.errors import HopstudyError
from hopstudy.store.db import Warehouse
from hopstudy.store.plan_sql import CONDITION_COLUMNS

if TYPE_CHECKING:  # pandas loads with the analysis, not with `hopstudy status`
    import pandas as pd

RESULT_TABLES = (
    "table1_anova", "table2_pooled", "table3_pairwise", "table4_savings", "savings_by_ad",
    "table5_foot_size", "pooled_by_stiffness", "heights_vs_ce", "several_starts", "accepted_jump_counts",
    "predictions_vs_results", "whole_design_anova", "mixed_model", "power_analysis",
)

# Columns of each input that the analysis depends on; the fingerprint covers exactly these.
_FINGERPRINT_COLUMNS = {
    "conditions": ("protocol_id", "condition_id", "foot_radius_m", "extension_gain",
                   "extension_stiffness_n_per_m", "controller", "ad_gain", "ad_coefficient_kg_per_s"),
    "experiments": ("experiment_id", "condition_id", "date", "day", "starts", "jumps",
                    "joules_per_jump", "status"),
    "jumps": ("jump_id", "experiment_id", "apex_m", "decision"),
    "predictions": ("run_id", "point_index", "condition_id", "mode", "foot_radius_m",
                    "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s", "joules",
                    "calibrated_joules", "calibration_offset_j", "status"),
}
# Rows of an input the analysis can read: a sweep's points belong to no condition, so a sweep leaves the
# analysis as fresh as it was.
_FINGERPRINT_ROWS = {"predictions": ("condition_id", "condition_id IS NOT NULL")}


def input_hash(wh: Warehouse) -> str:
    """SHA-256 over the sorted input rows (ids, values, decisions) of every input that exists."""
    outer = hashlib.sha256()
    for name, wanted in _FINGERPRINT_COLUMNS.items():
        present = set(wh.columns(name))
        cols = [c for c in wanted if c in present]
        if not cols:
            outer.update(f"{name}:absent\n".encode())
            continue
        text = " || '|' || ".join(f"coalesce(CAST(\"{c}\" AS VARCHAR), '<null>')" for c in cols)
        column, condition = _FINGERPRINT_ROWS.get(name, (None, ""))
        where = f" WHERE {condition}" if column in present else ""
        digest, count = wh.con.execute(
            f"SELECT sha256(coalesce(string_agg(row_text, chr(10) ORDER BY row_text), '')), count(*)"
            f" FROM (SELECT {text} AS row_text FROM \"{name}\"{where})"
        ).fetchone()
        outer.update(f"{name}:{','.join(cols)}:{count}:{digest}\n".encode())
    return outer.hexdigest()


def protocol_ids_in_use(wh: Warehouse) -> list[str]:
    """Protocols whose conditions have usable experiments, most experiments first, newest on ties."""
    return [pid for pid, _, usable in experiments_per_version(wh) if usable]


def experiments_per_version(wh: Warehouse) -> list[tuple[str, int, int]]:
    """(protocol_id, experiments, usable experiments) of every stored version with experiments, in the
    order of `protocol_ids_in_use` (versions with none usable last, newest first)."""
    if not wh.has_relation("experiments"):
        return []
    rows = wh.con.execute(
        "SELECT c.protocol_id, count(*), count(*) FILTER (e.status = 'ok') FROM experiments e"
        " JOIN conditions c USING (condition_id) JOIN protocols p ON p.protocol_id = c.protocol_id"
        " GROUP BY c.protocol_id, p.stored_at ORDER BY count(*) FILTER (e.status = 'ok') DESC, p.stored_at DESC"
    ).fetchall()
    return [(str(pid), int(n), int(ok)) for pid, n, ok in rows]


def conditions_by_version(wh: Warehouse) -> dict[str, pd.DataFrame]:
    """The stored conditions of every protocol version that has experiments, in the order of
    `experiments_per_version`."""
    return {pid: load_conditions(wh, pid) for pid, _, _ in experiments_per_version(wh)}


def newest_protocol_id(wh: Warehouse) -> str | None:
    row = wh.con.execute("SELECT protocol_id FROM protocols ORDER BY stored_at DESC LIMIT 1").fetchone()
    return row[0] if row else None


def load_conditions(wh: Warehouse, protocol_id: str) -> pd.DataFrame:
    """Stored conditions of one protocol version."""
    return wh.con.execute(f"SELECT {CONDITION_COLUMNS} FROM conditions WHERE protocol_id = ? ORDER BY study_order",
                          [protocol_id]).df()


def load_experiments(wh: Warehouse, condition_ids: list[str]) -> pd.DataFrame:
    """Experiments of the given conditions, every status, with the columns the analysis uses."""
    import pandas as pd

    present = set(wh.columns("experiments"))
    optional = [c for c in ("day", "plan_id", "run") if c in present]
    cols = ["experiment_id", "condition_id", "date", "starts", "jumps", "joules_per_jump", "status", *optional]
    if not condition_ids or not present:
        return pd.DataFrame(columns=list(dict.fromkeys([*cols, "day"])))
    frame = wh.con.execute(
        f"SELECT {', '.join(cols)} FROM experiments WHERE list_contains(?, condition_id)"
        f" ORDER BY experiment_id{', run' if 'run' in present else ''}",
        [condition_ids],
    ).df()
    if "day" not in frame.columns:
        frame["day"] = pd.NA
    return frame


def load_jumps(wh: Warehouse, experiment_ids: list[str]) -> pd.DataFrame:
    """Every jump of the given experiments (any decision): jump_id, experiment_id, apex_m, decision."""
    import pandas as pd

    if not experiment_ids or not wh.has_relation("jumps"):
        return pd.DataFrame(columns=["jump_id", "experiment_id", "jump_index", "apex_m", "decision"])
    return wh.con.execute(
        "SELECT jump_id, experiment_id, jump_index, apex_m, decision FROM jumps"
        " WHERE list_contains(?, experiment_id) ORDER BY experiment_id, jump_index",
        [experiment_ids],
    ).df()


def load_predictions(wh: Warehouse, condition_ids: list[str]) -> pd.DataFrame:
    """The newest prediction run that covers any of the conditions (preferring mode 'paper'), ok rows."""
    import pandas as pd

    present = set(wh.columns("predictions"))
    if not present or not condition_ids:
        return pd.DataFrame()
    calibrated = "calibrated_joules" if "calibrated_joules" in present else "CAST(NULL AS DOUBLE)"
    offset = "calibration_offset_j" if "calibration_offset_j" in present else "CAST(NULL AS DOUBLE)"
    row = wh.con.execute(
        "SELECT run_id FROM predictions WHERE list_contains(?, condition_id) AND status = 'ok'"
        " GROUP BY run_id, mode ORDER BY (mode = 'paper') DESC, max(created_at) DESC LIMIT 1",
        [condition_ids],
    ).fetchone()
    if row is None:
        return pd.DataFrame()
    return wh.con.execute(
        f"SELECT run_id, condition_id, mode, joules, {calibrated} AS calibrated_joules,"
        f" {offset} AS calibration_offset_j FROM predictions"
        " WHERE run_id = ? AND list_contains(?, condition_id) AND status = 'ok' ORDER BY point_index",
        [row[0], condition_ids],
    ).df()


def write_analysis(wh: Warehouse, run: dict, tables: dict[str, pd.DataFrame]) -> None:
    """Record a run and replace every result table with its rows, all in one transaction."""
    unknown = set(tables) - set(RESULT_TABLES)
    if unknown:
        raise ValueError(f"not analysis result tables: {sorted(unknown)}")
    for name, frame in tables.items():
        stored = set(wh.columns(name))
        missing = [c for c in frame.columns if c not in stored]
        if missing:
            raise HopstudyError(f"{wh.path}: table {name} has no column(s) {missing}; this warehouse's analysis"
                                " tables come from an older hopstudy (rebuild the warehouse)")
    with wh.transaction() as con:
        con.execute(
            "INSERT INTO analysis_runs (analysis_run_id, created_at, input_hash, protocol_id, data_protocol_id,"
            " hopstudy_version,"
            " alpha, two_sample_procedure, pool_ad_coefficients, p_adjust, planned, bootstrap_seed, n_boot,"
            " n_experiments_used, n_experiments_excluded, n_jumps_used, elapsed_s, tables_json)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [run["analysis_run_id"], run["created_at"], run["input_hash"], run["protocol_id"],
             run["data_protocol_id"],
             run["hopstudy_version"], run["alpha"], run["two_sample_procedure"], run["pool_ad_coefficients"],
             list(run["p_adjust"]), list(run["planned"]), run["bootstrap_seed"], run["n_boot"],
             run["n_experiments_used"], run["n_experiments_excluded"], run["n_jumps_used"],
             run["elapsed_s"], json.dumps(run["tables"], sort_keys=True)],
        )
        for name in RESULT_TABLES:
            con.execute(f"DELETE FROM {name}")
            frame = tables.get(name)
            if frame is None or frame.empty:
                continue
            with wh.registered("analysis_rows", frame):
                con.execute(f"INSERT INTO {name} BY NAME SELECT * FROM analysis_rows")


def analysis_is_stale(wh: Warehouse) -> bool:
    """True when the inputs changed since the last analysis run (or there has been none)."""
    last = last_analysis_run(wh)
    return last is None or last["input_hash"] != input_hash(wh)


def last_analysis_run(wh: Warehouse) -> dict | None:
    """The newest analysis run as a dict, or None when the warehouse has never been analysed."""
    if not wh.has_relation("analysis_runs"):
        return None
    cur = wh.con.execute("SELECT * FROM analysis_runs ORDER BY created_at DESC, analysis_run_id DESC LIMIT 1")
    row = cur.fetchone()
    if row is None:
        return None
    return dict(zip([d[0] for d in cur.description], row))


def read_result(wh: Warehouse, name: str) -> pd.DataFrame:
    """One result table as stored."""
    if name not in RESULT_TABLES:
        raise ValueError(f"not an analysis result table: {name}")
    return wh.con.execute(f"SELECT * FROM {name}").df()
