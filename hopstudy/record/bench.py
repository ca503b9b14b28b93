"""What the plan says about one experiment at the bench: its date and the protocol's jumps, duration and
start mark (read from the warehouse once, before recording, so the warehouse is not held open)."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from hopstudy.errors import HopstudyError


@dataclass(frozen=True)
class BenchPlan:
    experiment_id: str
    plan_id: str
    date: str
    jumps: int
    duration_min: float
    start_mark_m: float


def bench_plan(wh, experiment_id: str, today: dt.date | None = None) -> BenchPlan:
    """The planned experiment `experiment_id` (its day's date, else today's); an id not in any stored plan
    is an error with close matches."""
    from hopstudy.ingest_stage import suggest
    from hopstudy.jumps import DEFAULT_EXPECTED_JUMPS, DEFAULT_START_MARK_M
    from hopstudy.protocol import stored_protocol
    from hopstudy.store import plan_sql

    slot = plan_sql.experiment_slot(wh, experiment_id)
    if slot is None:
        close = suggest(experiment_id, plan_sql.planned_experiment_ids(wh))
        hint = f"; did you mean {', '.join(close)}?" if close else "; run `hopstudy plan` first or check the id"
        raise HopstudyError(f"experiment {experiment_id} is not in the stored plan{hint}")
    content = plan_sql.load_protocol_json(wh, slot["protocol_id"])
    if content is None:
        jumps, duration_min, mark_m = DEFAULT_EXPECTED_JUMPS, 12.0, DEFAULT_START_MARK_M
    else:
        exp = stored_protocol(content, f"{wh.path}: stored protocol {slot['protocol_id']}").experiment
        jumps, duration_min, mark_m = exp.jumps, exp.duration_min, exp.start_mark_m
    date = slot["date"] or (today or dt.date.today()).isoformat()
    return BenchPlan(experiment_id, slot["plan_id"], date, jumps, float(duration_min), float(mark_m))
