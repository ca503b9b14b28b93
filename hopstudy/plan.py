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
  shuffled); `auto` picks block order for days with at least `auto_block_min_per_day` experiments;
- extra CE controls are spread over the gain's days in proportion to their slots, and on such a gain
  the day's CE runs are placed at seeded random gaps among its AD runs (the run sheet states the rule,
  `hopstudy.runsheet.ORDER_RULE`); a plan without extra controls draws nothing for this and is as it always was;
- with a start date, day 1 is on that date and each later day on the next weekday (or the next day,
  weekends included).
"""

from __future__ import annotations

import datetime as dt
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
    dates: dict[int, str] = field(default_factory=dict, compare=False)  # day -> ISO date; empty: undated

    @property
    def plan_sha256(self) -> str:
        return hashlib.sha256(self.slots.to_csv(index=False).encode()).hexdigest()

    def counts(self) -> pd.Series:
        return self.slots.groupby("condition_id", sort=False).size()


def lab_dates(start: dt.date, days: int, weekends: bool = False) -> list[dt.date]:
    """The dates of `days` experiment days: the first on `start` (the date asked for, a weekend day too), the
    later ones on the following days, or the following weekdays only."""
    out, day = [start][:days], start + dt.timedelta(days=1)
    while len(out) < days:
        if weekends or day.weekday() < 5:
            out.append(day)
        day += dt.timedelta(days=1)
    return out


def _date_key(start: dt.date | None, weekends: bool) -> list:
    """What dates add to a plan's identity: nothing for an undated plan (its id stays as before)."""
    return [] if start is None else [start.isoformat(), bool(weekends)]


@dataclass
class _Phase:
    gain: float
    conditions: list[Condition]
    ce: Condition | None
    needs: dict[str, int]
    ce_count: int
    start: int = 0
    size: int = 0

    @property
    def ad_total(self) -> int:
        return sum(self.needs[c.condition_id] for c in self.conditions if c.controller == "AD")

    @property
    def ce_need(self) -> int:
        return self.needs[self.ce.condition_id] if self.ce else 0


def _split_days(days: int, weights: list[int]) -> list[list[int]]:
    """Candidate day splits across feet, closest to each foot's share of the work first."""
    n_feet = len(weights)
    if n_feet == 1:
        return [[days]]
    total = sum(weights) or 1
    ideal = [days * w / total for w in weights]
    if n_feet == 2:
        options = [[d, days - d] for d in range(1, days)]
        return sorted(options, key=lambda s: (abs(s[0] - ideal[0]), -s[0]))
    base = [max(1, int(x)) for x in ideal]
    i = 0
    while sum(base) < days:
        base[i % n_feet] += 1
        i += 1
    return [base]


def _overlap_days(phase: _Phase, per_day: int) -> list[int]:
    if phase.size == 0:
        return []
    first = phase.start // per_day
    last = (phase.start + phase.size - 1) // per_day
    return list(range(first, last + 1))


def _layout_phases(phases: list[_Phase]) -> None:
    start = 0
    for ph in phases:
        ph.size = ph.ad_total + ph.ce_count
        ph.start = start
        start += ph.size


def _plan_foot(
    protocol: Protocol, foot_conditions: list[Condition], n_days: int, per_day: int, needs: dict[str, int]
) -> list[_Phase]:
    """Choose how many CE controls each extension gain gets so every day-gain pair holds a CE."""
    phases = []
    for gain in protocol.gain_sequence():
        conds = [c for c in foot_conditions if c.extension_gain == gain]
        ce = next((c for c in conds if c.controller == "CE"), None)
        ph = _Phase(gain, conds, ce, needs, 0)
        ph.ce_count = ph.ce_need
        if ph.ad_total or ph.ce_count:
            phases.append(ph)
    need = sum(ph.ad_total + ph.ce_count for ph in phases)
    capacity = n_days * per_day
    extra = capacity - need
    if extra < 0:
        raise PlanInfeasible(
            "at least N experiments per condition",
            f"foot {foot_conditions[0].foot_radius_m:g} m needs {need} experiments, its {n_days} day(s) x"
            f" {per_day} give {capacity}",
        )
    with_ce = [ph for ph in phases if ph.ce]
    if extra and not with_ce:
        raise PlanInfeasible("extra slots are CE controls", "the protocol has no CE condition")
    for i in range(extra):
        with_ce[i % len(with_ce)].ce_count += 1
    sched = protocol.schedule
    ce_rule = sched.ce_at_every_extension_gain_used or sched.ce_every_day
    for _ in range(capacity + 1):
        _layout_phases(phases)
        short = [ph for ph in phases if ce_rule and ph.ce_count < len(_overlap_days(ph, per_day))]
        if not short:
            break
        donors = sorted(
            (ph for ph in with_ce if ph.ce_count - max(ph.ce_need, len(_overlap_days(ph, per_day))) > 0),
            key=lambda ph: -(ph.ce_count - len(_overlap_days(ph, per_day))),
        )
        if not donors or short[0].ce is None:
            ph = short[0]
            raise PlanInfeasible(
                "a CE run at every extension gain used that day",
                f"extension gain {ph.gain:g} spans {len(_overlap_days(ph, per_day))} days but only"
                f" {ph.ce_count} CE runs fit; use more days or fewer experiments per day",
            )
        donors[0].ce_count -= 1
        short[0].ce_count += 1
    return phases


def _phase_experiments(ph: _Phase, rng: np.random.Generator) -> list[Condition]:
    """Replicate sets (each condition still needed once, shuffled), with the extra CE controls spread
    evenly through them."""
    members = [c for c in ph.conditions if c.controller == "AD"] + ([ph.ce] if ph.ce else [])
    required: list[Condition] = []
    for r in range(max((ph.needs[c.condition_id] for c in members), default=0)):
        rep = [c for c in members if ph.needs[c.condition_id] > r]
        required.extend(rep[i] for i in rng.permutation(len(rep)))
    n_extra = ph.ce_count - ph.ce_need
    size = len(required) + n_extra
    # extra i sits in the middle of the i-th of n_extra equal stretches of the gain's slots, so each
    # day gets its share of the controls instead of the gain's last day getting them all
    extra_at = {(2 * i + 1) * size // (2 * n_extra) for i in range(n_extra)}
    rest = iter(required)
    return [ph.ce if i in extra_at else next(rest) for i in range(size)]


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


def _spread_controls(ordered: list[tuple[Condition, int | None]], controls: list[Condition],
                     rng: np.random.Generator) -> list[tuple[Condition, int | None]]:
    """Place a day's CE controls among its ordered AD runs at seeded random places.

    With k controls and m AD runs (k <= m), control i goes into a random gap of the i-th of k equal
    stretches of the gaps before each AD run: one control per gap, so never two side by side, none
    after the day's last AD run, and the early part of the day gets its share. With more controls
    than AD runs every gap gets as even a share as it can (random gaps take the remainder).
    """
    m, k = len(ordered), len(controls)
    if m == 0 or k == 0:
        return [(c, None) for c in controls] + ordered
    per_gap = [0] * m
    if k <= m:
        for i in range(k):
            lo, hi = i * m // k, (i + 1) * m // k
            per_gap[lo + int(rng.integers(hi - lo))] += 1
    else:
        q, r = divmod(k, m)
        per_gap = [q] * m
        for g in rng.choice(m, r, replace=False):
            per_gap[int(g)] += 1
    out: list[tuple[Condition, int | None]] = []
    for g, item in enumerate(ordered):
        out.extend((controls[0], None) for _ in range(per_gap[g]))
        out.append(item)
    return out


def make_plan(
    protocol: Protocol, days: int, per_day: int, order: Order = "auto", seed: int = 0,
    per_condition: int | None = None, start: dt.date | None = None, weekends: bool = False,
) -> Plan:
    """Build a schedule obeying every rule of the protocol, or raise PlanInfeasible; with `start`,
    day 1 is on that date and later days on the following weekdays (every day with `weekends`)."""
    _check_args(days, per_day, order, seed)
    conditions = protocol.conditions()
    min_per = max(protocol.schedule.min_experiments_per_condition, per_condition or 0)
    total_need = len(conditions) * min_per
    if days * per_day < total_need:
        raise PlanInfeasible(
            f"at least {min_per} experiments per condition",
            f"{len(conditions)} conditions x {min_per} = {total_need} experiments, but {days} days x"
            f" {per_day} per day = {days * per_day} slots",
        )
    needs = {c.condition_id: min_per for c in conditions}
    key = json.dumps([protocol.sha256, days, per_day, order, seed, min_per, *_date_key(start, weekends)])
    slots = _schedule(protocol, needs, days, per_day, order, seed, first_day=1, width=max(2, len(str(days))))
    dates = {} if start is None else {i + 1: d.isoformat() for i, d in enumerate(lab_dates(start, days, weekends))}
    return _finish(protocol, slots, key, days, per_day, order, seed, min_per, dates)


def replan(
    protocol: Protocol, base: Plan | pd.DataFrame, done: dict[str, int], from_day: int, days: int, per_day: int,
    order: Order = "auto", seed: int = 0, per_condition: int | None = None, start: dt.date | None = None,
    weekends: bool = False, base_dates: dict[int, str] | None = None,
) -> Plan:
    """Plan `days` more days from `from_day` on, keeping every slot of the base plan before that day.

    `done` counts, per condition_id, the experiments that actually ran (a skipped slot does not
    count; a repeated or unplanned run does). The new days cover what is still short of the minimum.
    Kept days keep their dates; new days start on `start`, or (a dated base plan without `start`) on
    the lab day after the base plan's last date at or before `from_day`, or stay undated.
    """
    _check_args(days, per_day, order, seed)
    base_slots = base.slots if isinstance(base, Plan) else base
    kept = base_slots[base_slots["day"] < from_day].copy()
    min_per = max(protocol.schedule.min_experiments_per_condition, per_condition or 0)
    conditions = protocol.conditions()
    needs = {c.condition_id: max(0, min_per - int(done.get(c.condition_id, 0))) for c in conditions}
    if days * per_day < sum(needs.values()):
        raise PlanInfeasible(
            f"at least {min_per} experiments per condition",
            f"{sum(needs.values())} experiments are still needed, but {days} days x {per_day} per day ="
            f" {days * per_day} slots",
        )
    width = max(2, len(str(from_day + days - 1)), *(len(e.split("-")[0]) - 1 for e in kept["experiment_id"]))
    base_id = str(base_slots["plan_id"].iloc[0]) if len(base_slots) else ""
    old_dates = dict(base.dates if isinstance(base, Plan) else base_dates or {})
    kept_dates = {d: v for d, v in old_dates.items() if d < from_day}
    if start is None and kept_dates:
        last = dt.date.fromisoformat(kept_dates[max(kept_dates)])
        start = lab_dates(last, 2, weekends)[1]
    key = json.dumps([protocol.sha256, base_id, from_day, sorted(done.items()), days, per_day, order, seed, min_per,
                      *_date_key(start, weekends)])
    new = _schedule(protocol, needs, days, per_day, order, seed, first_day=from_day, width=width)
    slots = pd.concat([kept.drop(columns=["plan_id"]), new], ignore_index=True) if len(kept) else new
    dates = dict(kept_dates)
    if start is not None:
        dates.update({from_day + i: d.isoformat() for i, d in enumerate(lab_dates(start, days, weekends))})
    return _finish(protocol, slots, key, from_day - 1 + days, per_day, order, seed, min_per, dates)


def _check_args(days: int, per_day: int, order: str, seed: int = 0) -> None:
    if days < 1 or per_day < 1:
        raise HopstudyError("plan: --days and --per-day must be at least 1")
    if seed < 0:
        raise HopstudyError(f"plan: --seed must be a whole number >= 0, not {seed}")
    if order not in ("random", "block", "auto"):
        raise HopstudyError(f"plan: --order must be random, block or auto, not {order!r}")


def _schedule(
    protocol: Protocol, needs: dict[str, int], days: int, per_day: int, order: str, seed: int,
    first_day: int, width: int,
) -> pd.DataFrame:
    conditions = protocol.conditions()
    feet = [f for f in protocol.foot_sequence()
            if sum(needs[c.condition_id] for c in conditions if c.foot_radius_m == f)]
    if days < len(feet):
        raise PlanInfeasible(
            "large-foot days before small-foot days",
            f"one foot size per day needs at least {len(feet)} days, got {days}",
        )
    weights = [sum(needs[c.condition_id] for c in conditions if c.foot_radius_m == f) for f in feet]
    rng = np.random.default_rng(seed)
    last_error: PlanInfeasible | None = None
    for split in _split_days(days, weights):
        try:
            foot_phases = [
                _plan_foot(protocol, [c for c in conditions if c.foot_radius_m == foot], n, per_day, needs)
                for foot, n in zip(feet, split)
            ]
            break
        except PlanInfeasible as exc:
            last_error = last_error or exc
    else:
        assert last_error is not None
        raise last_error

    rows = []
    width = max(width, len(str(per_day)))
    day_offset = first_day - 1
    for phases, n_days in zip(foot_phases, split):
        day_groups: dict[int, list[tuple[list[Condition], bool]]] = {d: [] for d in range(n_days)}
        for ph in phases:
            seq = _phase_experiments(ph, rng)
            _ensure_ce_per_day(seq, ph, per_day)
            chunk: dict[int, list[Condition]] = {}
            for i, c in enumerate(seq):
                chunk.setdefault((ph.start + i) // per_day, []).append(c)
            for d, members in chunk.items():
                day_groups[d].append((members, ph.ce_count > ph.ce_need))
        for d in range(n_days):
            day = day_offset + d + 1
            mode = order
            if order == "auto":
                mode = "block" if per_day >= protocol.schedule.auto_block_min_per_day else "random"
            slot = 0
            for group, spread in day_groups[d]:
                if spread:  # a gain with extra controls: its AD runs in the day's order, CE spread among them
                    ad = [c for c in group if c.controller == "AD"]
                    ordered = _spread_controls(_order_group(ad, mode, rng), [c for c in group if c not in ad], rng)
                else:
                    ordered = _order_group(group, mode, rng)
                for cond, block in ordered:
                    slot += 1
                    rows.append({
                        "experiment_id": f"D{day:0{width}d}-E{slot:0{width}d}",
                        "day": day, "slot": slot, "condition_id": cond.condition_id, "code": cond.code,
                        "foot_radius_m": cond.foot_radius_m, "extension_gain": cond.extension_gain,
                        "extension_stiffness_n_per_m": cond.extension_stiffness_n_per_m,
                        "controller": cond.controller, "ad_gain": cond.ad_gain,
                        "ad_coefficient_kg_per_s": cond.ad_coefficient_kg_per_s,
                        "day_order": mode, "block": block, "seed": seed,
                    })
        day_offset += n_days
    return pd.DataFrame(rows)


_SLOT_COLUMNS = ["plan_id", "experiment_id", "day", "slot", "condition_id", "code", "foot_radius_m",
                 "extension_gain", "extension_stiffness_n_per_m", "controller", "ad_gain",
                 "ad_coefficient_kg_per_s", "seed", "day_order", "block"]


def _finish(protocol: Protocol, slots: pd.DataFrame, key: str, days: int, per_day: int, order: str, seed: int,
            min_per: int, dates: dict[int, str] | None = None) -> Plan:
    plan_id = "P" + hashlib.sha256(key.encode()).hexdigest()[:10]
    slots = slots.copy()
    slots["plan_id"] = plan_id
    slots["block"] = slots["block"].astype("Int64")
    slots = slots[_SLOT_COLUMNS].sort_values(["day", "slot"], ignore_index=True)
    return Plan(plan_id, protocol.protocol_id, days, per_day, order, seed, min_per, slots, dict(dates or {}))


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
    return problems


def store_plan(wh, protocol: Protocol, plan: Plan, source_path: str | None = None) -> bool:
    """Store the protocol version, its conditions and the plan; False if the plan was already stored."""
    from hopstudy.store import plan_sql

    plan_sql.save_protocol(wh, protocol, source_path)
    row = {"plan_id": plan.plan_id, "protocol_id": plan.protocol_id, "days": plan.days, "per_day": plan.per_day,
           "order_choice": plan.order, "seed": plan.seed, "min_per_condition": plan.min_per_condition,
           "plan_sha256": plan.plan_sha256}
    return plan_sql.save_plan(wh, row, plan.slots, plan.dates)


@dataclass(frozen=True)
class PlanResult:
    plan: Plan
    stored: bool
    html_path: object
    csv_path: object
    warehouse_path: object
    passive_csv_path: object = None
    warnings: tuple[str, ...] = ()


def plan_study(
    wh, protocol: Protocol, days: int, per_day: int, order: str = "auto", seed: int = 0,
    per_condition: int | None = None, out_dir="reports/run-sheets", replan_from: str | None = None,
    from_day: int | None = None, source_path=None, start: dt.date | None = None, weekends: bool = False,
) -> PlanResult:
    """The `plan` stage: make (or re-make) the plan, store it with its protocol in the open warehouse
    `wh`, write the run sheet into `out_dir`.

    With `replan_from`, days before `from_day` of that plan stay exactly as they are, and what ran
    (the ingested experiments, or the planned slots where nothing is ingested yet) sets what the
    new days still have to cover.
    """
    from hopstudy.runsheet import write_run_sheet
    from hopstudy.store import plan_sql

    source = None if source_path is None else str(source_path)
    if replan_from is None:
        plan = make_plan(protocol, days, per_day, order, seed, per_condition, start, weekends)
    else:
        if from_day is None or from_day < 2:
            raise HopstudyError("plan: --replan needs --from-day D (D >= 2), the first day to plan anew")
        base = plan_sql.plan_slots(wh, replan_from)
        if base.empty:
            raise HopstudyError(f"plan: no stored plan {replan_from!r} in {wh.path}")
        base_protocol = plan_sql.plan_protocol_id(wh, replan_from)
        if base_protocol != protocol.protocol_id:
            raise HopstudyError(
                f"{source or protocol.protocol_id}: is protocol version {protocol.protocol_id}, but plan"
                f" {replan_from} was made under {base_protocol}; re-plan with that protocol file (or plan anew)"
            )
        done = plan_sql.ran_counts(wh, replan_from, from_day)
        plan = replan(protocol, base, done, from_day, days, per_day, order, seed, per_condition, start, weekends,
                      plan_sql.plan_dates(wh, replan_from))
    stored = store_plan(wh, protocol, plan, source)
    html_path, csv_path, passive_path = write_run_sheet(plan, protocol, out_dir)
    return PlanResult(plan, stored, html_path, csv_path, wh.path, passive_path, _ids_taken(wh, protocol, plan))


def _ids_taken(wh, protocol: Protocol, plan: Plan) -> tuple[str, ...]:
    """A warning when some of the plan's experiment ids already ran under another design in this
    warehouse: their sheet rows will be refused (experiment and jump ids are the warehouse's)."""
    from hopstudy.store import ingest_sql, plan_sql

    if not wh.has_relation("experiments_raw"):
        return ()
    other = ingest_sql.runs_of_other_designs(wh, "", plan_sql.versions_of_design(wh, protocol.protocol_id))
    taken = [e for e in plan.slots["experiment_id"] if e in other]
    if not taken:
        return ()
    versions = sorted({other[e][0] for e in taken})
    warning = (f"{len(taken)} of this plan's experiment ids already ran under another design ({', '.join(taken[:3])}"
               f"{', ...' if len(taken) > 3 else ''}: protocol version {', '.join(versions)}); sheet rows naming"
               " them will be refused in this warehouse: plan another study into its own (--warehouse FILE), or"
               " run only the days whose ids are free")
    return (warning,)
