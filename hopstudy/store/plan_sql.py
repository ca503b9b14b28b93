"""Storage of protocol versions, conditions and plans."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

    from hopstudy.protocol import Protocol

from hopstudy.store.db import Warehouse


def save_protocol(wh: Warehouse, protocol: Protocol, source_path: str | None = None) -> str:
    """Store a protocol version and its conditions once; returns its protocol_id."""
    pid = protocol.protocol_id
    with wh.transaction() as con:
        if con.execute("SELECT 1 FROM protocols WHERE protocol_id = ?", [pid]).fetchone():
            return pid
        con.execute(
            "INSERT INTO protocols (protocol_id, name, sha256, title, source_path, content_json)"
            " VALUES (?, ?, ?, ?, ?, ?)",
            [pid, protocol.study.name, protocol.sha256, protocol.study.title, source_path,
             json.dumps(protocol.model_dump(mode="json"), sort_keys=True)],
        )
        rows = [
            (c.protocol_id, c.condition_id, c.code, c.foot_radius_m, c.extension_gain,
             c.extension_stiffness_n_per_m, c.controller, c.ad_gain, c.ad_coefficient_kg_per_s, i)
            for i, c in enumerate(protocol.conditions())
        ]
        con.executemany("INSERT INTO conditions VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)
    return pid


def load_protocol_json(wh: Warehouse, protocol_id: str | None = None) -> dict | None:
    """The stored content of a protocol version (the newest when no id is given)."""
    if protocol_id is None:
        row = wh.con.execute("SELECT content_json FROM protocols ORDER BY stored_at DESC LIMIT 1").fetchone()
    else:
        row = wh.con.execute("SELECT content_json FROM protocols WHERE protocol_id = ?", [protocol_id]).fetchone()
    return json.loads(row[0]) if row else None


def save_plan(wh: Warehouse, plan_row: dict, slots: pd.DataFrame, dates: dict[int, str] | None = None) -> bool:
    """Store a plan, its slots and its days' dates; False when the identical plan is already stored."""
    with wh.transaction() as con:
        if con.execute("SELECT 1 FROM plans WHERE plan_id = ?", [plan_row["plan_id"]]).fetchone():
            return False
        con.execute(
            "INSERT INTO plans (plan_id, protocol_id, days, per_day, order_choice, seed, min_per_condition,"
            " plan_sha256) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [plan_row[k] for k in ("plan_id", "protocol_id", "days", "per_day", "order_choice", "seed",
                                   "min_per_condition", "plan_sha256")],
        )
        frame = slots[["plan_id", "experiment_id", "day", "slot", "condition_id", "seed", "day_order", "block"]]
        with wh.registered("new_slots", frame):
            con.execute("INSERT INTO plan_slots SELECT * FROM new_slots")
        if dates:
            con.executemany("INSERT INTO plan_days (plan_id, day, date) VALUES (?, ?, ?)",
                            [(plan_row["plan_id"], int(d), v) for d, v in sorted(dates.items())])
    return True


def plan_dates(wh: Warehouse, plan_id: str) -> dict[int, str]:
    """Day -> ISO date of a stored plan; empty for a plan made without dates."""
    rows = wh.con.execute("SELECT day, strftime(date, '%Y-%m-%d') FROM plan_days WHERE plan_id = ? ORDER BY day",
                          [plan_id]).fetchall()
    return {int(d): v for d, v in rows}


def plan_slots(wh: Warehouse, plan_id: str | None = None) -> pd.DataFrame:
    """Slots of one plan (the newest when no id is given), joined with their conditions."""
    import pandas as pd
    if plan_id is None:
        row = wh.con.execute("SELECT plan_id FROM plans ORDER BY created_at DESC LIMIT 1").fetchone()
        if row is None:
            return pd.DataFrame()
        plan_id = row[0]
    return wh.query_df(
        "SELECT s.*, c.code, c.foot_radius_m, c.extension_gain, c.extension_stiffness_n_per_m, c.controller,"
        " c.ad_gain, c.ad_coefficient_kg_per_s FROM plan_slots s JOIN conditions c USING (condition_id)"
        " WHERE s.plan_id = ? ORDER BY s.day, s.slot",
        [plan_id],
    )


def ran_counts(wh: Warehouse, plan_id: str, before_day: int) -> dict[str, int]:
    """Experiments per condition that ran on the plan's days before `before_day`.

    Uses the ingested experiments where there are any; otherwise assumes the planned slots ran.
    """
    if wh.has_relation("experiments"):
        rows = wh.con.execute(
            "SELECT e.condition_id, count(*) FROM experiments e JOIN plan_slots s"
            " ON s.plan_id = ? AND s.experiment_id = e.experiment_id WHERE s.day < ? AND e.status <> 'stale'"
            " GROUP BY 1",
            [plan_id, before_day],
        ).fetchall()
        if rows:
            return {cid: int(n) for cid, n in rows}
    rows = wh.con.execute(
        "SELECT condition_id, count(*) FROM plan_slots WHERE plan_id = ? AND day < ? GROUP BY 1",
        [plan_id, before_day],
    ).fetchall()
    return {cid: int(n) for cid, n in rows}


def plans_newest_first(wh: Warehouse) -> list[tuple[str, str]]:
    """(plan_id, protocol_id) of every stored plan, the newest first."""
    return [(r[0], r[1]) for r in wh.con.execute(
        "SELECT plan_id, protocol_id FROM plans ORDER BY created_at DESC, plan_id DESC").fetchall()]


def plan_protocol_id(wh: Warehouse, plan_id: str) -> str | None:
    row = wh.con.execute("SELECT protocol_id FROM plans WHERE plan_id = ?", [plan_id]).fetchone()
    return row[0] if row else None


PLAN_VS_ACTUAL_COLUMNS = ("experiment_id", "plan_id", "day", "slot", "condition_id", "runs", "first_date", "status")

# A planned slot is missing (no current run), repeated (several), reordered (its place among the day's
# experiments that ran, in the order they first ran, is not its place in the plan) or ran; a current run
# of no plan is unplanned (listed in the order the sheets first show it). Only runs under a protocol
# version of the plan's design count ($versions): another study in the same warehouse reuses the
# experiment ids.
_PLAN_VS_ACTUAL = """
WITH slots AS (
    SELECT s.experiment_id, s.plan_id, s.day, s.slot, s.condition_id
    FROM plan_slots s JOIN conditions c USING (condition_id) WHERE s.plan_id = $plan_id
), runs AS (
    SELECT e.experiment_id, e.plan_id, e.condition_id, e.date,
           row_number() OVER (ORDER BY e.date, e.source_sha256, e.line_no) AS pos
    FROM experiments_raw e LEFT JOIN plans p ON p.plan_id = e.plan_id
    WHERE e.status = 'current' AND list_contains($versions, coalesce(p.protocol_id, e.protocol_id))
), ran AS (
    SELECT experiment_id, count(*) AS n, min(date) AS first_date, min(pos) AS first_pos
    FROM runs WHERE plan_id IS NOT NULL GROUP BY 1
), placed AS (
    SELECT s.experiment_id,
           row_number() OVER (PARTITION BY s.day ORDER BY r.first_pos) AS ran_place,
           row_number() OVER (PARTITION BY s.day ORDER BY s.slot) AS planned_place
    FROM slots s JOIN ran r USING (experiment_id)
)
SELECT experiment_id, plan_id, day, slot, condition_id, runs, first_date, status FROM (
    SELECT s.experiment_id, s.plan_id, s.day, s.slot, s.condition_id, coalesce(r.n, 0) AS runs, r.first_date,
           CASE WHEN r.n IS NULL THEN 'missing' WHEN r.n > 1 THEN 'repeated'
                WHEN p.ran_place <> p.planned_place THEN 'reordered' ELSE 'ran' END AS status,
           0 AS part, s.day AS o1, s.slot AS o2
    FROM slots s LEFT JOIN ran r USING (experiment_id) LEFT JOIN placed p USING (experiment_id)
    UNION ALL
    SELECT experiment_id, NULL, NULL, NULL, arg_min(condition_id, pos), count(*), min(date), 'unplanned',
           1, min(pos), 0
    FROM runs WHERE plan_id IS NULL GROUP BY experiment_id
) ORDER BY part, o1, o2"""


# The columns of a stored condition that the design comparisons read (`hopstudy.versions`)
CONDITION_COLUMNS = ("protocol_id, condition_id, code, foot_radius_m, extension_gain, extension_stiffness_n_per_m,"
                     " controller, ad_gain, ad_coefficient_kg_per_s")


def versions_of_design(wh: Warehouse, protocol_id: str) -> list[str]:
    """The stored protocol versions with the design of this version (itself always among them)."""
    from hopstudy.versions import same_design

    cur = wh.con.execute(f"SELECT {CONDITION_COLUMNS} FROM conditions ORDER BY protocol_id, study_order")
    names = [d[0] for d in cur.description]
    by_version: dict[str, list[dict]] = {}
    for values in cur.fetchall():
        by_version.setdefault(values[0], []).append(dict(zip(names, values)))
    same = same_design(by_version[protocol_id], by_version)[0] if protocol_id in by_version else []
    return same if protocol_id in same else [protocol_id, *same]


def _plan_vs_actual(wh: Warehouse, plan_id: str | None):
    """The query of this plan (the newest when None) against the runs of its design's versions."""
    row = wh.con.execute("SELECT plan_id, protocol_id FROM plans WHERE plan_id = coalesce(?, (SELECT plan_id"
                         " FROM plans ORDER BY created_at DESC LIMIT 1))", [plan_id]).fetchone()
    plan_id, versions = (row[0], versions_of_design(wh, row[1])) if row else (plan_id, [])
    return wh.con.execute(_PLAN_VS_ACTUAL, {"plan_id": plan_id, "versions": versions})


def plan_vs_actual_rows(wh: Warehouse, plan_id: str | None = None) -> list[tuple]:
    """Planned slots against the current runs (PLAN_VS_ACTUAL_COLUMNS), one row each: missing, repeated,
    reordered, ran, or unplanned for a run of no plan."""
    return _plan_vs_actual(wh, plan_id).fetchall()


def plan_vs_actual(wh: Warehouse, plan_id: str | None = None) -> pd.DataFrame:
    """`plan_vs_actual_rows` as a DataFrame."""
    return _plan_vs_actual(wh, plan_id).df()


def experiment_slot(wh: Warehouse, experiment_id: str) -> dict | None:
    """Where an experiment sits in the newest plan that holds it: plan, day, the day's date (None for a plan
    made without dates) and the plan's protocol; None when no stored plan has it."""
    row = wh.con.execute(
        "SELECT s.plan_id, s.day, strftime(d.date, '%Y-%m-%d'), p.protocol_id FROM plan_slots s"
        " JOIN plans p USING (plan_id) LEFT JOIN plan_days d ON d.plan_id = s.plan_id AND d.day = s.day"
        " WHERE s.experiment_id = ? ORDER BY p.created_at DESC LIMIT 1",
        [experiment_id],
    ).fetchone()
    if row is None:
        return None
    return {"plan_id": row[0], "day": int(row[1]), "date": row[2], "protocol_id": row[3]}


def planned_experiment_ids(wh: Warehouse) -> list[str]:
    """Every experiment id of the stored plans (for did-you-mean)."""
    return [r[0] for r in wh.con.execute("SELECT DISTINCT experiment_id FROM plan_slots ORDER BY 1").fetchall()]
