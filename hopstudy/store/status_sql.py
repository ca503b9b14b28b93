"""Counts behind `hopstudy status`."""

from __future__ import annotations

import math

from hopstudy.store.db import Warehouse


def _int(v):
    return int(v) if isinstance(v, (int, float)) and not (isinstance(v, float) and math.isnan(v)) else v


LATEST_PLAN = "(SELECT plan_id FROM plans ORDER BY created_at DESC LIMIT 1)"

_SECTIONS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    # (section, the relations it needs, one query returning one row)
    ("plan", (), f"""
        SELECT (SELECT count(*) FROM plans) AS plans, coalesce({LATEST_PLAN}, '') AS latest_plan,
               (SELECT count(*) FROM plan_slots WHERE plan_id = {LATEST_PLAN}) AS planned_experiments,
               (SELECT count(DISTINCT day) FROM plan_slots WHERE plan_id = {LATEST_PLAN}) AS planned_days"""),
    ("raw_files", ("raw_files",), """
        SELECT count(*) FILTER (WHERE status = 'current') AS current_files,
               count(*) FILTER (WHERE status = 'superseded') AS superseded_versions,
               count(*) FILTER (WHERE status = 'current' AND kind = 'sheet') AS sheets,
               count(*) FILTER (WHERE status = 'current' AND kind = 'charger') AS charger_logs,
               count(*) FILTER (WHERE status = 'current' AND kind = 'passive') AS passive_calibrations,
               count(*) FILTER (WHERE status = 'current' AND kind = 'pot') AS pot_logs,
               coalesce(sum(lines_total) FILTER (WHERE status = 'current'), 0) AS lines_total,
               coalesce(sum(lines_damaged) FILTER (WHERE status = 'current'), 0) AS lines_damaged,
               count(*) FILTER (WHERE status = 'current' AND lines_damaged > 0) AS files_with_damage
        FROM raw_files"""),
    ("charger_records", ("raw_files", "charger_records"),
     "SELECT count(*) AS charger_records FROM charger_records WHERE status = 'current'"),
    # charges no current sheet row or calibration point names are counted apart, never as pending review
    ("charges", ("charge_review",), """
        SELECT count(*) FILTER (WHERE in_use) AS current,
               count(*) FILTER (WHERE in_use AND flag_reason IS NOT NULL) AS flagged,
               count(*) FILTER (WHERE in_use AND decision = 'pending') AS pending,
               count(*) FILTER (WHERE in_use AND decision = 'accepted') AS accepted,
               count(*) FILTER (WHERE in_use AND decision = 'rejected') AS rejected,
               coalesce(list({'path': path, 'sha256': charger_sha256, 'flag_reason': flag_reason,
                              'counter_mah': counter_mah, 'integrated_mah': integrated_mah, 'decision': decision}
                             ORDER BY decision <> 'pending', path) FILTER (WHERE in_use AND flag_reason IS NOT NULL),
                        []) AS flagged_charges,
               count(*) FILTER (WHERE NOT in_use) AS not_used,
               coalesce(list({'path': path, 'sha256': charger_sha256, 'flag_reason': flag_reason,
                              'decision': decision} ORDER BY path) FILTER (WHERE NOT in_use), [])
                 AS not_used_charges
        FROM charge_review"""),
    ("experiments", ("experiments",), f"""
        SELECT count(*) AS run, count(*) FILTER (WHERE status = 'ok') AS usable,
               count(*) FILTER (WHERE status <> 'ok') AS excluded, count(*) FILTER (WHERE unplanned) AS unplanned,
               count(*) FILTER (WHERE status = 'missing_passive') AS missing_passive,
               count(*) FILTER (WHERE status = 'missing_charge') AS missing_charge,
               count(*) FILTER (WHERE status = 'excluded_flagged_charge') AS flagged_charge,
               (SELECT count(*) FROM plan_slots s WHERE s.plan_id = {LATEST_PLAN}
                  AND NOT EXISTS (SELECT 1 FROM exps e WHERE e.experiment_id = s.experiment_id)) AS missing
        FROM exps"""),
    ("experiment_versions", ("experiments", "experiment_versions"), """
        SELECT count(*) FILTER (WHERE status = 'superseded') AS superseded_versions,
               count(DISTINCT experiment_id) FILTER (WHERE status = 'superseded') AS corrected_experiments
        FROM experiment_versions"""),
    ("jumps", ("jumps",), """
        SELECT count(*) AS detected, count(*) FILTER (WHERE auto_flags <> '') AS flagged,
               count(*) FILTER (WHERE decision = 'pending') AS pending_review,
               count(*) FILTER (WHERE decision = 'accepted') AS accepted,
               count(*) FILTER (WHERE decision = 'rejected') AS rejected
        FROM jumps"""),
    ("jump_detections", ("jumps", "jump_detections", "raw_files"), """
        SELECT (SELECT count(*) FILTER (WHERE stale) FROM jump_detections) AS stale_detections,
               (SELECT count(*) FROM raw_files r WHERE r.kind = 'pot' AND r.status = 'current'
                  AND NOT EXISTS (SELECT 1 FROM jump_detections d WHERE d.source_sha256 = r.sha256))
                 AS unsegmented_pot_logs"""),
    ("predictions", ("predictions",), """
        SELECT count(DISTINCT run_id) AS runs, count(*) AS points,
               count(*) FILTER (WHERE status <> 'ok') AS failed_points,
               count(*) FILTER (WHERE calibrated_joules IS NOT NULL) AS calibrated_points
        FROM predictions"""),
)
# sections whose counts are folded into another's
_INTO = {"charger_records": "raw_files", "experiment_versions": "experiments", "jump_detections": "jumps"}


def status_counts(wh: Warehouse) -> dict[str, dict]:
    """Planned, run, ingested, damaged, reviewed and stale counts, section by section, and the plan's days:
    one query over the relations this warehouse has (a status is read dozens of times a day)."""
    have = wh.relations()
    parts = [f'(SELECT s FROM ({sql}) s) AS "{name}"' for name, needs, sql in _SECTIONS
             if all(n in have for n in needs)]
    parts.append(f'(SELECT list(d ORDER BY d.day) FROM ({_days_sql(have)}) d) AS "days"')
    # the experiments view (charges, reviews and the passive fit joined) is read once for all sections
    exps = ("WITH exps AS MATERIALIZED (SELECT experiment_id, status, unplanned, date, charged_mah, pot_sha256"
            " FROM experiments) " if "experiments" in have else "")
    cur = wh.con.execute(exps + "SELECT " + ",\n".join(parts))
    row = cur.fetchone()
    found = {d[0]: v for d, v in zip(cur.description, row)}
    out: dict[str, dict] = {}
    for name, value in found.items():
        if name == "days":
            continue
        counts = {k: _int(v) for k, v in value.items()}
        if name in _INTO:
            out[_INTO[name]].update(counts)
        else:
            out[name] = counts
    if out["plan"]["latest_plan"]:
        out["days"] = [{k: _int(v) for k, v in d.items()} for d in found["days"] or []]
    else:
        out.get("experiments", {}).pop("missing", None)
    return out


def _days_sql(have: set[str]) -> str:
    """Per day of the latest plan: its date, and how many of its experiments are planned, run (on an
    ingested sheet), ingested (charge and pot log in the warehouse), segmented (jumps detected) and
    reviewed (every jump decided), with the jumps still pending."""
    runs = "SELECT NULL::TEXT AS experiment_id, NULL::DATE AS ran_on, NULL::BOOLEAN AS ingested WHERE FALSE"
    if "experiments" in have:
        pot_in = ("pot_sha256 IS NULL OR pot_sha256 IN (SELECT source_sha256 FROM pot_logs WHERE status = 'current')"
                  if "pot_logs" in have else "pot_sha256 IS NULL")
        runs = f"""SELECT experiment_id, min(date) AS ran_on,
                          bool_and(charged_mah IS NOT NULL AND ({pot_in})) AS ingested
                   FROM exps GROUP BY 1"""
    jumps = "SELECT NULL::TEXT AS experiment_id, 0 AS n, 0 AS pending WHERE FALSE"
    if "jumps" in have:
        jumps = """SELECT experiment_id, count(*) AS n, count(*) FILTER (WHERE decision = 'pending') AS pending
                   FROM jumps GROUP BY 1"""
    dates = (f"SELECT day, strftime(date, '%Y-%m-%d') AS date FROM plan_days WHERE plan_id = {LATEST_PLAN}"
             if "plan_days" in have else "SELECT NULL::INTEGER AS day, NULL::TEXT AS date WHERE FALSE")
    return f"""
        WITH runs AS ({runs}), jumps_by AS ({jumps}), dates AS ({dates})
        SELECT s.day, any_value(d.date) AS date, count(*) AS planned, count(r.experiment_id) AS run,
               count(*) FILTER (WHERE r.ingested) AS ingested, count(*) FILTER (WHERE j.n > 0) AS segmented,
               count(*) FILTER (WHERE j.n > 0 AND j.pending = 0) AS reviewed,
               coalesce(sum(j.pending), 0) AS pending_jumps, strftime(min(r.ran_on), '%Y-%m-%d') AS ran_on
        FROM plan_slots s LEFT JOIN runs r USING (experiment_id) LEFT JOIN jumps_by j USING (experiment_id)
             LEFT JOIN dates d ON d.day = s.day
        WHERE s.plan_id = {LATEST_PLAN} GROUP BY s.day"""
