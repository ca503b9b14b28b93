"""Storage of protocol versions, conditions and plans."""

from __future__ import annotations

import json

import pandas as pd

from hopstudy.protocol import Protocol
from hopstudy.store.db import Warehouse
from hopstudy.store.ingest_sql import experiments_current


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


def plan_protocol_id(wh: Warehouse, plan_id: str) -> str | None:
    row = wh.con.execute("SELECT protocol_id FROM plans WHERE plan_id = ?", [plan_id]).fetchone()
    return row[0] if row else None


def plan_vs_actual(wh: Warehouse, plan_id: str | None = None) -> pd.DataFrame:
    """Planned slots against the current runs: ran / missing / unplanned / repeated / reordered."""
    slots = plan_slots(wh, plan_id)
    runs = experiments_current(wh)
    cols = ["experiment_id", "plan_id", "day", "slot", "condition_id", "runs", "first_date", "status"]
    out = []
    if not slots.empty:
        ran = runs[runs["plan_id"].notna()] if not runs.empty else runs
        counts = ran.groupby("experiment_id").size().to_dict() if not ran.empty else {}
        first = ran.groupby("experiment_id")["date"].min().to_dict() if not ran.empty else {}
        order = {}
        if not ran.empty:
            firsts = ran.sort_values(["date", "source_sha256", "line_no"]).drop_duplicates("experiment_id")
            order = {e: i for i, e in enumerate(firsts["experiment_id"])}
        for day, group in slots.groupby("day"):
            done = group[group["experiment_id"].isin(order)]
            actual = sorted(done["experiment_id"], key=order.get)
            planned = list(done.sort_values("slot")["experiment_id"])
            moved = {a for a, b in zip(actual, planned) if a != b}
            for _, s in group.iterrows():
                e = s["experiment_id"]
                n = int(counts.get(e, 0))
                status = ("missing" if n == 0 else "repeated" if n > 1 else "reordered" if e in moved else "ran")
                out.append([e, s["plan_id"], int(day), int(s["slot"]), s["condition_id"], n, first.get(e), status])
    if not runs.empty:
        extra = runs[runs["plan_id"].isna()]
        for e, group in extra.groupby("experiment_id", sort=False):
            out.append([e, None, None, None, group["condition_id"].iloc[0], len(group), group["date"].min(),
                        "unplanned"])
    return pd.DataFrame(out, columns=cols)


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
