"""Counts behind `hopstudy status`."""

from __future__ import annotations

import math

from hopstudy.store.db import Warehouse


def _one(wh: Warehouse, sql: str) -> dict:
    cur = wh.con.execute(sql)
    names = [d[0] for d in cur.description]
    row = cur.fetchone()
    return {n: (int(v) if isinstance(v, (int, float)) and not math.isnan(v) else v) for n, v in zip(names, row)}


def status_counts(wh: Warehouse) -> dict[str, dict]:
    """Planned, run, ingested, damaged, reviewed and stale counts, section by section."""
    out: dict[str, dict] = {}
    out["plan"] = _one(wh, """
        SELECT (SELECT count(*) FROM plans) AS plans,
               coalesce((SELECT plan_id FROM plans ORDER BY created_at DESC LIMIT 1), '') AS latest_plan,
               (SELECT count(*) FROM plan_slots WHERE plan_id = (SELECT plan_id FROM plans ORDER BY created_at DESC
                LIMIT 1)) AS planned_experiments,
               (SELECT count(DISTINCT day) FROM plan_slots WHERE plan_id = (SELECT plan_id FROM plans
                ORDER BY created_at DESC LIMIT 1)) AS planned_days""")
    if wh.has_relation("raw_files"):
        out["raw_files"] = _one(wh, """
            SELECT count(*) FILTER (WHERE status = 'current') AS current_files,
                   count(*) FILTER (WHERE status = 'superseded') AS superseded_versions,
                   count(*) FILTER (WHERE status = 'current' AND kind = 'sheet') AS sheets,
                   count(*) FILTER (WHERE status = 'current' AND kind = 'charger') AS charger_logs,
                   count(*) FILTER (WHERE status = 'current' AND kind = 'passive') AS passive_calibrations,
                   count(*) FILTER (WHERE status = 'current' AND kind = 'pot') AS pot_logs,
                   coalesce(sum(lines_total) FILTER (WHERE status = 'current'), 0) AS lines_total,
                   coalesce(sum(lines_damaged) FILTER (WHERE status = 'current'), 0) AS lines_damaged,
                   count(*) FILTER (WHERE status = 'current' AND lines_damaged > 0) AS files_with_damage
            FROM raw_files""")
    if wh.has_relation("charger_records"):
        out["raw_files"]["charger_records"] = _one(
            wh, "SELECT count(*) AS n FROM charger_records WHERE status = 'current'")["n"]
    if wh.has_relation("charge_review"):
        out["charges"] = _one(wh, """
            SELECT count(*) AS current, count(*) FILTER (WHERE flag_reason IS NOT NULL) AS flagged,
                   count(*) FILTER (WHERE decision = 'pending') AS pending,
                   count(*) FILTER (WHERE decision = 'accepted') AS accepted,
                   count(*) FILTER (WHERE decision = 'rejected') AS rejected
            FROM charge_review""")
        out["charges"]["flagged_charges"] = [
            {"path": r[0], "sha256": r[1], "flag_reason": r[2], "counter_mah": r[3], "integrated_mah": r[4],
             "decision": r[5]}
            for r in wh.con.execute(
                "SELECT path, charger_sha256, flag_reason, counter_mah, integrated_mah, decision FROM charge_review"
                " WHERE flag_reason IS NOT NULL ORDER BY decision <> 'pending', path").fetchall()]
    if wh.has_relation("experiments"):
        out["experiments"] = _one(wh, """
            SELECT count(*) AS run,
                   count(*) FILTER (WHERE status = 'ok') AS usable,
                   count(*) FILTER (WHERE status <> 'ok') AS excluded,
                   count(*) FILTER (WHERE unplanned) AS unplanned
            FROM experiments""")
        if wh.has_relation("experiment_versions"):
            out["experiments"].update(_one(wh, """
                SELECT count(*) FILTER (WHERE status = 'superseded') AS superseded_versions,
                       count(DISTINCT experiment_id) FILTER (WHERE status = 'superseded') AS corrected_experiments
                FROM experiment_versions"""))
        if out["plan"]["latest_plan"]:
            out["experiments"].update(_one(wh, f"""
                SELECT count(*) AS missing FROM plan_slots s
                WHERE s.plan_id = '{out["plan"]["latest_plan"]}'
                  AND NOT EXISTS (SELECT 1 FROM experiments e WHERE e.experiment_id = s.experiment_id)"""))
    if wh.has_relation("jumps"):
        out["jumps"] = _one(wh, """
            SELECT count(*) AS detected,
                   count(*) FILTER (WHERE auto_flags <> '') AS flagged,
                   count(*) FILTER (WHERE decision = 'pending') AS pending_review,
                   count(*) FILTER (WHERE decision = 'accepted') AS accepted,
                   count(*) FILTER (WHERE decision = 'rejected') AS rejected
            FROM jumps""")
        if wh.has_relation("jump_detections"):
            out["jumps"].update(_one(wh, "SELECT count(*) FILTER (WHERE stale) AS stale_detections FROM jump_detections"))
            out["jumps"].update(_one(wh, """
                SELECT count(*) AS unsegmented_pot_logs FROM raw_files r
                WHERE r.kind = 'pot' AND r.status = 'current'
                  AND NOT EXISTS (SELECT 1 FROM jump_detections d WHERE d.source_sha256 = r.sha256)"""))
    if wh.has_relation("experiments"):
        out["experiments"].update(_one(wh, """
            SELECT count(*) FILTER (WHERE status = 'missing_passive') AS missing_passive,
                   count(*) FILTER (WHERE status = 'missing_charge') AS missing_charge,
                   count(*) FILTER (WHERE status = 'excluded_flagged_charge') AS flagged_charge
            FROM experiments"""))
    if out["plan"]["latest_plan"]:
        out["days"] = days_status(wh, out["plan"]["latest_plan"])
    if wh.has_relation("predictions"):
        out["predictions"] = _one(wh, """
            SELECT count(DISTINCT run_id) AS runs, count(*) AS points,
                   count(*) FILTER (WHERE status <> 'ok') AS failed_points,
                   count(*) FILTER (WHERE calibrated_joules IS NOT NULL) AS calibrated_points
            FROM predictions""")
    return out


def days_status(wh: Warehouse, plan_id: str) -> list[dict]:
    """Per day of the plan: its date, and how many of its experiments are planned, run (on an ingested
    sheet), ingested (charge and pot log in the warehouse), segmented (jumps detected) and reviewed
    (every jump decided), with the jumps still pending."""
    has = {name: wh.has_relation(name) for name in ("experiments", "jumps", "pot_logs", "plan_days")}
    runs = "SELECT NULL::TEXT AS experiment_id, NULL::DATE AS ran_on, NULL::BOOLEAN AS ingested WHERE FALSE"
    if has["experiments"]:
        pot_in = ("pot_sha256 IS NULL OR pot_sha256 IN (SELECT source_sha256 FROM pot_logs WHERE status = 'current')"
                  if has["pot_logs"] else "pot_sha256 IS NULL")
        runs = f"""SELECT experiment_id, min(date) AS ran_on,
                          bool_and(charged_mah IS NOT NULL AND ({pot_in})) AS ingested
                   FROM experiments GROUP BY 1"""
    jumps = "SELECT NULL::TEXT AS experiment_id, 0 AS n, 0 AS pending WHERE FALSE"
    if has["jumps"]:
        jumps = """SELECT experiment_id, count(*) AS n, count(*) FILTER (WHERE decision = 'pending') AS pending
                   FROM jumps GROUP BY 1"""
    dates = ("SELECT day, strftime(date, '%Y-%m-%d') AS date FROM plan_days WHERE plan_id = $plan_id"
             if has["plan_days"] else "SELECT NULL::INTEGER AS day, NULL::TEXT AS date WHERE FALSE")
    cur = wh.con.execute(f"""
        WITH runs AS ({runs}), jumps_by AS ({jumps}), dates AS ({dates})
        SELECT s.day, any_value(d.date) AS date, count(*) AS planned, count(r.experiment_id) AS run,
               count(*) FILTER (WHERE r.ingested) AS ingested, count(*) FILTER (WHERE j.n > 0) AS segmented,
               count(*) FILTER (WHERE j.n > 0 AND j.pending = 0) AS reviewed,
               coalesce(sum(j.pending), 0) AS pending_jumps, strftime(min(r.ran_on), '%Y-%m-%d') AS ran_on
        FROM plan_slots s LEFT JOIN runs r USING (experiment_id) LEFT JOIN jumps_by j USING (experiment_id)
             LEFT JOIN dates d ON d.day = s.day
        WHERE s.plan_id = $plan_id GROUP BY s.day ORDER BY s.day""", {"plan_id": plan_id})
    names = [d[0] for d in cur.description]
    return [{n: (int(v) if isinstance(v, (int, float)) else v) for n, v in zip(names, row)} for row in cur.fetchall()]
