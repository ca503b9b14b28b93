"""Seeded study schedules that obey the protocol's rules.

`make_plan` turns a protocol, a number of days, experiments per day, an ordering choice and a seed
into days x slots, each slot an experiment id and a condition, or raises `PlanInfeasible` naming the
rule that cannot be met with those numbers. The same inputs give the same plan, byte for byte.

How the rules are met:
- at least `min_experiments_per_condition` of every condition; extra slots become CE controls;
- one foot size per day, large-foot days first; within a foot, the stiffer extension gain first
  (a day may cross from one gain to the next, and then runs both, stiff first);
- a CE run on every day, and at every extension gain whose AD runs that day holds;
- within a day (and gain), randomised order, or block order (each block holds each condition once,
  shuffled); `auto` picks block order for days with at least `auto_block_min_per_day` experiments.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pandas as pd

from hopstudy.errors import HopstudyError
from hopstudy.protocol import Condition, Protocol

Order = Literal["random", "block", "auto"]


class PlanInfeasible(HopstudyError):
    """The requested numbers cannot satisfy a named scheduling rule."""

    def __init__(self, rule: str, detail: str):
        self.rule = rule
        super().__init__(f"plan infeasible: rule '{rule}' cannot be met: {detail}")


@dataclass(frozen=True)
class Plan:
    plan_id: str
    protocol_id: str
    days: int
    per_day: int
    order: str
    seed: int
    min_per_condition: int
    slots: pd.DataFrame = field(repr=False, compare=False)

    @property
    def plan_sha256(self) -> str:
        return hashlib.sha256(self.slots.to_csv(index=False).encode()).hexdigest()

    def counts(self) -> pd.Series:
        return self.slots.groupby("condition_id", sort=False).size()


@dataclass
class _Phase:
    gain: float
    conditions: list[Condition]
    ce: Condition | None
    ce_count: int
    start: int = 0
    size: int = 0


def _split_days(days: int, n_feet: int) -> list[list[int]]:
    """Candidate day splits across feet, most even first, earlier feet taking any extra day."""
    if n_feet == 1:
        return [[days]]
    if n_feet == 2:
        options = [[d, days - d] for d in range(1, days)]
        return sorted(options, key=lambda s: (abs(s[0] - s[1]), -s[0]))
    base, extra = divmod(days, n_feet)
    return [[base + (1 if i < extra else 0) for i in range(n_feet)]]


def _overlap_days(phase: _Phase, per_day: int) -> list[int]:
    if phase.size == 0:
        return []
    first = phase.start // per_day
    last = (phase.start + phase.size - 1) // per_day
    return list(range(first, last + 1))


def _layout_phases(phases: list[_Phase], min_per: int) -> None:
    start = 0
    for ph in phases:
        ph.size = (len(ph.conditions) - (1 if ph.ce else 0)) * min_per + ph.ce_count
        ph.start = start
        start += ph.size


def _plan_foot(
    protocol: Protocol, foot_conditions: list[Condition], n_days: int, per_day: int, min_per: int
) -> list[_Phase]:
    """Choose how many CE controls each extension gain gets so every day-gain pair holds a CE."""
    phases = []
    for gain in protocol.gain_sequence():
        conds = [c for c in foot_conditions if c.extension_gain == gain]
        ce = next((c for c in conds if c.controller == "CE"), None)
        phases.append(_Phase(gain, conds, ce, min_per if ce else 0))
    need = sum(len(ph.conditions) * min_per for ph in phases)
    capacity = n_days * per_day
    extra = capacity - need
    if extra < 0:
        raise PlanInfeasible(
            "at least N experiments per condition",
            f"a foot size with {len(foot_conditions)} conditions x {min_per} needs {need} slots,"
            f" its {n_days} day(s) x {per_day} give {capacity}",
        )
    with_ce = [ph for ph in phases if ph.ce]
    if extra and not with_ce:
        raise PlanInfeasible("extra slots are CE controls", "the protocol has no CE condition")
    for i in range(extra):
        with_ce[i % len(with_ce)].ce_count += 1
    sched = protocol.schedule
    for _ in range(capacity + 1):
        _layout_phases(phases, min_per)
        short = []
        for ph in phases:
            days_used = len(_overlap_days(ph, per_day))
            if ph.ce and sched.ce_at_every_extension_gain_used and ph.ce_count < days_used:
                short.append(ph)
        if not short:
            break
        donors = sorted(
            (ph for ph in with_ce if ph.ce_count - max(min_per, len(_overlap_days(ph, per_day))) > 0),
            key=lambda ph: -(ph.ce_count - len(_overlap_days(ph, per_day))),
        )
        if not donors:
            ph = short[0]
            raise PlanInfeasible(
                "a CE run at every extension gain used that day",
                f"extension gain {ph.gain:g} spans {len(_overlap_days(ph, per_day))} days but only"
                f" {ph.ce_count} CE runs fit; use more days or fewer experiments per day",
            )
        donors[0].ce_count -= 1
        short[0].ce_count += 1
    if sched.ce_every_day and not with_ce:
        raise PlanInfeasible("at least one CE control per day", "the protocol has no CE condition")
    return phases


def _phase_experiments(ph: _Phase, min_per: int, rng: np.random.Generator) -> list[Condition]:
    """Replicate sets (each condition once, shuffled), then the extra CE controls."""
    ad = [c for c in ph.conditions if c.controller == "AD"]
    seq: list[Condition] = []
    for _ in range(min_per):
        rep = ad + ([ph.ce] if ph.ce else [])
        seq.extend(rep[i] for i in rng.permutation(len(rep)))
    seq.extend([ph.ce] * (ph.ce_count - (min_per if ph.ce else 0)))
    return seq


def _ensure_ce_per_day(seq: list[Condition], ph: _Phase, per_day: int) -> None:
    """Swap experiments so each day the phase touches holds at least one of its CE runs."""
    if ph.ce is None:
        return
    by_day: dict[int, list[int]] = {}
    for i in range(len(seq)):
        by_day.setdefault((ph.start + i) // per_day, []).append(i)
    for day, idx in by_day.items():
        if any(seq[i].controller == "CE" for i in idx):
            continue
        for other, oidx in by_day.items():
            ce_at = [i for i in oidx if seq[i].controller == "CE"]
            if other != day and len(ce_at) > 1:
                j, k = ce_at[-1], idx[-1]
                seq[j], seq[k] = seq[k], seq[j]
                break


def _order_group(group: list[Condition], mode: str, rng: np.random.Generator) -> list[tuple[Condition, int | None]]:
    if mode == "random":
        return [(group[i], None) for i in rng.permutation(len(group))]
    seen: dict[str, int] = {}
    blocks: dict[int, list[Condition]] = {}
    for c in group:
        b = seen.get(c.condition_id, 0)
        seen[c.condition_id] = b + 1
        blocks.setdefault(b, []).append(c)
    out = []
    for b in sorted(blocks):
        members = blocks[b]
        out.extend((members[i], b + 1) for i in rng.permutation(len(members)))
    return out


def make_plan(
    protocol: Protocol, days: int, per_day: int, order: Order = "auto", seed: int = 0,
    per_condition: int | None = None,
) -> Plan:
    """Build a schedule obeying every rule of the protocol, or raise PlanInfeasible."""
    if days < 1 or per_day < 1:
        raise HopstudyError("plan: --days and --per-day must be at least 1")
    if order not in ("random", "block", "auto"):
        raise HopstudyError(f"plan: --order must be random, block or auto, not {order!r}")
    conditions = protocol.conditions()
    min_per = max(protocol.schedule.min_experiments_per_condition, per_condition or 0)
    total_need = len(conditions) * min_per
    if days * per_day < total_need:
        raise PlanInfeasible(
            f"at least {min_per} experiments per condition",
            f"{len(conditions)} conditions x {min_per} = {total_need} experiments, but {days} days x"
            f" {per_day} per day = {days * per_day} slots",
        )
    feet = protocol.foot_sequence()
    if days < len(feet):
        raise PlanInfeasible(
            "large-foot days before small-foot days",
            f"one foot size per day needs at least {len(feet)} days, got {days}",
        )
    rng = np.random.default_rng(seed)
    last_error: PlanInfeasible | None = None
    for split in _split_days(days, len(feet)):
        try:
            foot_phases = [
                _plan_foot(protocol, [c for c in conditions if c.foot_radius_m == foot], n, per_day, min_per)
                for foot, n in zip(feet, split)
            ]
            break
        except PlanInfeasible as exc:
            last_error = last_error or exc
    else:
        assert last_error is not None
        raise last_error

    rows = []
    width = max(2, len(str(days)), len(str(per_day)))
    day_offset = 0
    for phases, n_days in zip(foot_phases, split):
        day_groups: dict[int, list[list[Condition]]] = {d: [] for d in range(n_days)}
        for ph in phases:
            seq = _phase_experiments(ph, min_per, rng)
            _ensure_ce_per_day(seq, ph, per_day)
            chunk: dict[int, list[Condition]] = {}
            for i, c in enumerate(seq):
                chunk.setdefault((ph.start + i) // per_day, []).append(c)
            for d, members in chunk.items():
                day_groups[d].append(members)
        for d in range(n_days):
            day = day_offset + d + 1
            mode = order
            if order == "auto":
                mode = "block" if per_day >= protocol.schedule.auto_block_min_per_day else "random"
            slot = 0
            for group in day_groups[d]:
                for cond, block in _order_group(group, mode, rng):
                    slot += 1
                    rows.append({
                        "experiment_id": f"D{day:0{width}d}-E{slot:0{width}d}",
                        "day": day, "slot": slot, "condition_id": cond.condition_id, "code": cond.code,
                        "foot_radius_m": cond.foot_radius_m, "extension_gain": cond.extension_gain,
                        "extension_stiffness_n_per_m": cond.extension_stiffness_n_per_m,
                        "controller": cond.controller, "ad_gain": cond.ad_gain,
                        "ad_coefficient_kg_per_s": cond.ad_coefficient_kg_per_s,
                        "day_order": mode, "block": block,
                    })
        day_offset += n_days

    key = json.dumps([protocol.sha256, days, per_day, order, seed, min_per])
    plan_id = "P" + hashlib.sha256(key.encode()).hexdigest()[:10]
    slots = pd.DataFrame(rows)
    slots.insert(0, "plan_id", plan_id)
    slots["seed"] = seed
    slots["block"] = slots["block"].astype("Int64")
    slots = slots[["plan_id", "experiment_id", "day", "slot", "condition_id", "code", "foot_radius_m",
                   "extension_gain", "extension_stiffness_n_per_m", "controller", "ad_gain",
                   "ad_coefficient_kg_per_s", "seed", "day_order", "block"]]
    return Plan(plan_id, protocol.protocol_id, days, per_day, order, seed, min_per, slots)


def check_plan(protocol: Protocol, plan: Plan) -> list[str]:
    """The rules a plan breaks (empty when it obeys them all); used by tests and `status`."""
    problems = []
    s = plan.slots
    counts = s.groupby("condition_id").size()
    for c in protocol.conditions():
        if counts.get(c.condition_id, 0) < plan.min_per_condition:
            problems.append(f"{c.code} has {counts.get(c.condition_id, 0)} < {plan.min_per_condition} experiments")
    foot_rank = {f: i for i, f in enumerate(protocol.foot_sequence())}
    gain_rank = {g: i for i, g in enumerate(protocol.gain_sequence())}
    seq = s.sort_values(["day", "slot"])
    ranks = list(zip(seq["foot_radius_m"].map(foot_rank), seq["extension_gain"].map(gain_rank)))
    if ranks != sorted(ranks):
        problems.append("foot/stiffness order broken")
    for day, g in s.groupby("day"):
        if g["foot_radius_m"].nunique() > 1:
            problems.append(f"day {day} mixes foot sizes")
        if protocol.schedule.ce_every_day and not (g["controller"] == "CE").any():
            problems.append(f"day {day} has no CE control")
        if protocol.schedule.ce_at_every_extension_gain_used:
            for gain, gg in g.groupby("extension_gain"):
                if (gg["controller"] == "AD").any() and not (gg["controller"] == "CE").any():
                    problems.append(f"day {day} runs AD at gain {gain:g} without a CE at that gain")
    if len(s) != plan.days * plan.per_day:
        problems.append("slot count differs from days x per_day")
    return problems


def store_plan(wh, protocol: Protocol, plan: Plan, source_path: str | None = None) -> bool:
    """Store the protocol version, its conditions and the plan; False if the plan was already stored."""
    from hopstudy.store import plan_sql

    plan_sql.save_protocol(wh, protocol, source_path)
    row = {"plan_id": plan.plan_id, "protocol_id": plan.protocol_id, "days": plan.days, "per_day": plan.per_day,
           "order_choice": plan.order, "seed": plan.seed, "min_per_condition": plan.min_per_condition,
           "plan_sha256": plan.plan_sha256}
    return plan_sql.save_plan(wh, row, plan.slots)


@dataclass(frozen=True)
class PlanResult:
    plan: Plan
    stored: bool
    html_path: object
    csv_path: object
    warehouse_path: object


def plan_study(
    protocol_path, days: int, per_day: int, order: str = "auto", seed: int = 0,
    per_condition: int | None = None, out_dir="reports/run-sheets", warehouse=None,
) -> PlanResult:
    """The `plan` stage: load the protocol, make the plan, store it, write the run sheet."""
    from hopstudy.protocol import load_protocol
    from hopstudy.runsheet import write_run_sheet
    from hopstudy.store import Warehouse

    protocol = load_protocol(protocol_path)
    plan = make_plan(protocol, days, per_day, order, seed, per_condition)
    with Warehouse.open(warehouse) as wh:
        stored = store_plan(wh, protocol, plan, str(protocol_path))
        wh_path = wh.path
    html_path, csv_path = write_run_sheet(plan, protocol, out_dir)
    return PlanResult(plan, stored, html_path, csv_path, wh_path)
