"""Reads of the report stage: every table and view the report shows, each optional.

A relation that does not exist yet (a stage not run, a migration not shipped) reads as None, so the
report can say what is missing instead of failing.
"""

from __future__ import annotations

import pandas as pd

from hopstudy.store.db import Warehouse
from hopstudy.store.stats_sql import protocol_ids_in_use


def read_relation(wh: Warehouse, name: str, known: set[str] | None = None) -> pd.DataFrame | None:
    """All rows of one table or view (None when it does not exist)."""
    known = wh.relations() if known is None else known
    if name not in known:
        return None
    return wh.con.execute(f'SELECT * FROM "{name}"').df()


_PROTOCOL_COLUMNS = "protocol_id, name, sha256, title, source_path, content_json, stored_at"


def latest_protocol(wh: Warehouse) -> dict | None:
    """The newest stored protocol version: id, name, sha256, title, source_path, content_json."""
    df = wh.con.execute(f"SELECT {_PROTOCOL_COLUMNS} FROM protocols ORDER BY stored_at DESC LIMIT 1").df()
    return None if df.empty else df.iloc[0].to_dict()


def analysed_protocol(wh: Warehouse, known: set[str]) -> tuple[dict | None, str]:
    """The stored protocol version whose design and analysis plan the results follow, and why that one: the
    version the newest analysis run followed, else the one most usable experiments belong to (the one
    `hopstudy analyze` would follow), else the newest stored."""
    candidates: list[tuple[str, str]] = []
    if "analysis_runs" in known:
        row = wh.con.execute("SELECT protocol_id FROM analysis_runs ORDER BY created_at DESC, analysis_run_id DESC"
                             " LIMIT 1").fetchone()
        if row is not None:
            candidates.append((row[0], "the version the last `hopstudy analyze` followed"))
    candidates.extend((pid, "the version most usable experiments belong to") for pid in protocol_ids_in_use(wh)[:1])
    for pid, why in candidates:
        df = wh.con.execute(f"SELECT {_PROTOCOL_COLUMNS} FROM protocols WHERE protocol_id = ?", [pid]).df()
        if not df.empty:
            return df.iloc[0].to_dict(), why
    return latest_protocol(wh), "the newest stored version"


def latest_plan(wh: Warehouse, protocol_id: str | None = None) -> dict | None:
    """The newest plan row (plan_id, protocol_id, days, per_day, order_choice, seed, plan_sha256, ...), of one
    protocol version when it has a plan, else of any."""
    df = wh.con.execute("SELECT * FROM plans ORDER BY protocol_id IS NOT DISTINCT FROM ? DESC, created_at DESC,"
                        " plan_id LIMIT 1", [protocol_id]).df()
    return None if df.empty else df.iloc[0].to_dict()


def conditions(wh: Warehouse, protocol_id: str | None = None) -> pd.DataFrame:
    """Conditions in study order (of one protocol version, or all)."""
    if protocol_id is None:
        return wh.con.execute("SELECT * FROM conditions ORDER BY protocol_id, study_order").df()
    return wh.con.execute("SELECT * FROM conditions WHERE protocol_id = ? ORDER BY study_order",
                          [protocol_id]).df()


def _experiments(onto: dict[str, str] | None) -> tuple[str, list]:
    """The experiments relation: with `onto` (each condition of the analysed design's versions -> the
    analysed version's of the same code), only the experiments of that design, under the analysed
    version's condition ids (another study's conditions in the same warehouse are not this report's)."""
    if not onto:
        return "experiments", []
    relation = ("(SELECT * REPLACE (m.target_id AS condition_id) FROM experiments x"
                " JOIN (SELECT unnest(?::VARCHAR[]) AS source_id, unnest(?::VARCHAR[]) AS target_id) m"
                " ON m.source_id = x.condition_id)")
    return relation, [list(onto), list(onto.values())]


def energy_by_condition(wh: Warehouse, known: set[str], onto: dict[str, str] | None = None) -> pd.DataFrame | None:
    """Per condition: n, mean, SD and SE of joules per jump over experiments whose energy is usable;
    experiments of the conditions `onto` maps count for the condition they are mapped to."""
    if "experiments" not in known:
        return None
    experiments, params = _experiments(onto)
    return wh.con.execute(
        "SELECT c.condition_id, c.code, c.study_order, c.foot_radius_m, c.extension_stiffness_n_per_m,"
        " c.controller, c.ad_coefficient_kg_per_s,"
        " count(e.joules_per_jump) AS n,"
        " avg(e.joules_per_jump) AS mean_joules_per_jump,"
        " stddev_samp(e.joules_per_jump) AS sd_joules_per_jump,"
        " stddev_samp(e.joules_per_jump) / sqrt(count(e.joules_per_jump)) AS se_joules_per_jump"
        f" FROM conditions c JOIN {experiments} e USING (condition_id)"
        " WHERE e.joules_per_jump IS NOT NULL"
        " GROUP BY ALL ORDER BY c.study_order", params).df()


def apex_by_condition(wh: Warehouse, known: set[str], onto: dict[str, str] | None = None) -> pd.DataFrame | None:
    """Per condition: accepted jumps' n, mean, SD and SE of apex height (m), mapped as `energy_by_condition`."""
    if not {"jumps", "experiments"} <= known:
        return None
    experiments, params = _experiments(onto)
    return wh.con.execute(
        "SELECT c.condition_id, c.code, c.study_order, c.foot_radius_m, c.extension_stiffness_n_per_m,"
        " c.controller, c.ad_coefficient_kg_per_s,"
        " count(j.apex_m) AS n, avg(j.apex_m) AS mean_apex_m, stddev_samp(j.apex_m) AS sd_apex_m,"
        " stddev_samp(j.apex_m) / sqrt(count(j.apex_m)) AS se_apex_m"
        f" FROM jumps j JOIN (SELECT DISTINCT experiment_id, condition_id FROM {experiments}) e USING (experiment_id)"
        " JOIN conditions c USING (condition_id)"
        " WHERE j.decision = 'accepted' AND j.apex_m IS NOT NULL"
        " GROUP BY ALL ORDER BY c.study_order", params).df()


def jump_decisions(wh: Warehouse, known: set[str]) -> pd.DataFrame | None:
    """Counts of jumps by decision and automatic flags, and who decided."""
    if "jumps" not in known:
        return None
    return wh.con.execute(
        "SELECT decision, coalesce(CAST(auto_flags AS TEXT), '') AS auto_flags,"
        " coalesce(decided_by, '') AS decided_by, count(*) AS jumps"
        " FROM jumps GROUP BY ALL ORDER BY decision, jumps DESC").df()


def experiment_status_counts(wh: Warehouse, known: set[str]) -> pd.DataFrame | None:
    if "experiments" not in known:
        return None
    return wh.con.execute("SELECT status, count(*) AS experiments FROM experiments GROUP BY 1 ORDER BY 2 DESC").df()


def raw_files(wh: Warehouse, known: set[str]) -> pd.DataFrame | None:
    """Every raw file version ingested, in path order."""
    if "raw_files" not in known:
        return None
    return wh.con.execute(
        "SELECT path, sha256, kind, bytes, lines_total, lines_damaged, ingested_at, status"
        " FROM raw_files ORDER BY kind, path, ingested_at").df()


def damage_reasons(wh: Warehouse, known: set[str]) -> pd.DataFrame | None:
    """Damaged lines of the current raw files, counted by kind and reason."""
    if not {"damaged_lines", "raw_files"} <= known:
        return None
    return wh.con.execute(
        "SELECT r.kind, d.reason, count(*) AS lines, count(DISTINCT r.path) AS files"
        " FROM damaged_lines d JOIN raw_files r ON r.sha256 = d.sha256 AND r.status = 'current'"
        " GROUP BY ALL ORDER BY lines DESC").df()


def flagged_charges(wh: Warehouse, known: set[str]) -> pd.DataFrame | None:
    """The current flagged charges with both numbers and the decision in force, pending first; a charge no
    current sheet row or calibration point names comes last, said so, and is never shown as pending."""
    if "charge_review" not in known:
        return None
    return wh.con.execute(
        "SELECT path, flag_reason, counter_mah, integrated_mah,"
        " CASE WHEN in_use THEN decision WHEN decision = 'pending' THEN 'not used by any sheet or calibration'"
        " ELSE decision || '; not used by any sheet or calibration' END AS decision,"
        " coalesce(decided_by, '') AS decided_by"
        " FROM charge_review c WHERE flag_reason IS NOT NULL ORDER BY NOT in_use, c.decision <> 'pending', path").df()


def passive_fit(wh: Warehouse, known: set[str]) -> tuple[dict | None, pd.DataFrame | None]:
    """The passive-draw fit in force and the current calibration points behind it."""
    fit = None
    if "passive_fit_current" in known:
        df = wh.con.execute("SELECT * FROM passive_fit_current").df()
        fit = None if df.empty else df.iloc[0].to_dict()
    points = None
    if "passive_calibrations" in known:
        if fit is not None:
            points = wh.con.execute(
                "SELECT * FROM passive_calibrations WHERE status = 'current' AND source_sha256 = ?"
                " ORDER BY duration_min", [fit["source_sha256"]]).df()
        else:
            points = wh.con.execute(
                "SELECT * FROM passive_calibrations WHERE status = 'current' ORDER BY duration_min").df()
    return fit, points


def example_jumps(wh: Warehouse, known: set[str], run_id: str | None) -> tuple[pd.DataFrame, pd.DataFrame,
                                                                             pd.DataFrame] | None:
    """The example jumps stored with prediction run `run_id`: (one row per jump, their samples in time
    order, the ground-power grid); None when that run stored none."""
    if run_id is None or not {"example_jumps", "example_jump_samples", "ground_power_grid"} <= known:
        return None
    jumps = wh.con.execute("SELECT * FROM example_jumps WHERE run_id = ? ORDER BY controller", [run_id]).df()
    if jumps.empty:
        return None
    samples = wh.con.execute("SELECT * FROM example_jump_samples WHERE run_id = ? ORDER BY controller, sample_index",
                             [run_id]).df()
    grid = wh.con.execute("SELECT * FROM ground_power_grid WHERE run_id = ? ORDER BY depth_index, velocity_index",
                          [run_id]).df()
    return jumps, samples, grid


def latest_predictions(wh: Warehouse, known: set[str], sweep_prefix: str,
                       condition_ids: list[str] | None = None) -> pd.DataFrame | None:
    """Rows of the newest prediction run whose sweep name starts with `sweep_prefix` (and, with
    `condition_ids`, that predicted one of these conditions: another study's run is not this one's)."""
    if "predictions" not in known:
        return None
    row = wh.con.execute(
        "SELECT run_id FROM predictions WHERE starts_with(sweep_name, $prefix)"
        " AND ($ids IS NULL OR list_contains($ids, condition_id)) GROUP BY run_id"
        " ORDER BY max(created_at) DESC, run_id DESC LIMIT 1",
        {"prefix": sweep_prefix, "ids": condition_ids}).fetchone()
    if row is None:
        return None
    return wh.con.execute("SELECT * FROM predictions WHERE run_id = ? ORDER BY point_index", [row[0]]).df()


def pending_flagged_jumps(wh: Warehouse) -> list[tuple[str, object]]:
    """(jump_id, auto_flags) of the pending jumps that carry automatic flags."""
    known = wh.relations()
    if "jumps" not in known:
        return []
    rows = wh.con.execute(
        "SELECT jump_id, auto_flags FROM jumps WHERE decision = 'pending' AND auto_flags IS NOT NULL"
        " ORDER BY jump_id").fetchall()
    return [(j, f) for j, f in rows if f not in ("", "[]", "{}") and not (isinstance(f, (list, tuple)) and not f)]


def demo_counts(wh: Warehouse) -> dict[str, int]:
    """Experiments, current raw files, jumps and their decisions: the demo's closing summary."""
    known = wh.relations()
    out = {"experiments": 0, "raw_files": 0, "jumps": 0, "accepted": 0, "rejected": 0}
    if "experiments" in known:
        out["experiments"] = int(wh.con.execute("SELECT count(DISTINCT experiment_id) FROM experiments").fetchone()[0])
    if "raw_files" in known:
        out["raw_files"] = int(wh.con.execute("SELECT count(*) FROM raw_files WHERE status = 'current'").fetchone()[0])
    if "jumps" in known:
        row = wh.con.execute(
            "SELECT count(*), count(*) FILTER (decision = 'accepted'), count(*) FILTER (decision = 'rejected')"
            " FROM jumps").fetchone()
        out.update(jumps=int(row[0]), accepted=int(row[1]), rejected=int(row[2]))
    return out
