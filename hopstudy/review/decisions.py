"""Review decisions on detected jumps.

Every jump starts pending. A decision is appended (never overwritten) with who, when, why, how it
was made and the `signal_sha256` of the samples judged; the decision in force is the latest one on
the signal the jump has now. Re-ingesting identical bytes gives the same signal hash, so decisions
stay; changed samples give a new hash, so the jump is pending again while the old decision stays in
the history.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
import pandas as pd

from hopstudy.errors import HopstudyError
from hopstudy.jumps import flight_parabola
from hopstudy.store import jumps_sql
from hopstudy.store.db import Warehouse

METHODS = ("manual", "page", "accept_unflagged")
TRACE_MARGIN_S = 0.15
APEX_ZOOM_S = 0.04


@dataclass(frozen=True)
class Decision:
    jump_id: str
    signal_sha256: str
    decision: str
    reason: str | None
    decided_by: str
    decided_at: datetime
    method: str


@dataclass(frozen=True)
class UnflaggedAccepted:
    n_accepted: int
    jump_ids: tuple[str, ...]
    decided_by: str
    decided_at: datetime


def _now() -> datetime:
    return datetime.now(UTC)


def _who(by: str) -> str:
    who = (by or "").strip()
    if not who:
        raise HopstudyError("a decision needs the reviewer's name (--by NAME)")
    return who


def _current(wh: Warehouse, jump_id: str) -> dict:
    row = jumps_sql.jump_row(wh, jump_id)
    if row is None:
        raise HopstudyError(f"{jump_id}: no such jump (ids are EXPERIMENT_ID/JUMP_INDEX; see `hopstudy review --list`)")
    return row


def _decide(wh: Warehouse, jump_id: str, decision: str, by: str, reason: str | None, method: str) -> Decision:
    if method not in METHODS:
        raise HopstudyError(f"{method}: unknown decision method (one of {', '.join(METHODS)})")
    who = _who(by)
    row = _current(wh, jump_id)
    at = _now()
    reason = reason.strip() if reason and reason.strip() else None
    jumps_sql.insert_decisions(wh, [{"jump_id": jump_id, "signal_sha256": row["signal_sha256"],
                                     "decision": decision, "reason": reason, "decided_by": who,
                                     "method": method}], at)
    return Decision(jump_id, row["signal_sha256"], decision, reason, who, at, method)


def accept(wh: Warehouse, jump_id: str, by: str, reason: str | None = None, method: str = "manual") -> Decision:
    """Accept a jump (also one the automatic checks flagged: that is the reviewer's call)."""
    return _decide(wh, jump_id, "accepted", by, reason, method)


def reject(wh: Warehouse, jump_id: str, by: str, reason: str, method: str = "manual") -> Decision:
    """Reject a jump; the reason is required."""
    if not reason or not reason.strip():
        raise HopstudyError(f"{jump_id}: a rejection needs a reason (--reason TEXT)")
    return _decide(wh, jump_id, "rejected", by, reason, method)


def accept_unflagged(wh: Warehouse, by: str) -> UnflaggedAccepted:
    """Accept every pending jump without an automatic flag, recorded as one `accept_unflagged` act."""
    who = _who(by)
    at = _now()
    ids = jumps_sql.accept_pending_unflagged(wh, "no automatic flag (accept-unflagged)", who, "accept_unflagged", at)
    return UnflaggedAccepted(len(ids), tuple(ids), who, at)


@dataclass(frozen=True)
class Target:
    """One id a reviewer named: a jump (`D02-E04/7`) or a whole experiment (`D02-E04`), and the
    current jumps it stands for."""

    name: str
    jump_ids: tuple[str, ...]
    is_experiment: bool


@dataclass(frozen=True)
class BulkDecision:
    """What one review command wrote: per named id the jumps decided (or reset), all in one
    transaction with one time stamp; `unchanged` counts jumps a reset found already pending."""

    decision: str
    targets: tuple[Target, ...]
    n_written: int
    unchanged: int
    decided_by: str
    decided_at: datetime
    reason: str | None


def _normal(name: str) -> str:
    """An id as a typo-tolerant key: upper case, numbers without leading zeros (`d3-e6` = `D03-E06`)."""
    return re.sub(r"\d+", lambda m: str(int(m.group())), name.strip().upper())


def _close(name: str, candidates: Iterable[str]) -> list[str]:
    """The ids a mistyped one most likely meant: the same id but for case and zero padding, else the
    closest spellings."""
    pool = sorted(set(candidates))
    same = [c for c in pool if _normal(c) == _normal(name)]
    return same or difflib.get_close_matches(name, pool, n=2, cutoff=0.75)


def _unknown(name: str, by_experiment: dict[str, tuple[str, ...]], jump_ids: set[str]) -> str:
    experiment, slash, _index = name.partition("/")
    if slash and experiment in by_experiment:
        n = len(by_experiment[experiment])
        return f"{name} ({experiment} has jumps 1-{n})"
    near = _close(name, jump_ids if slash else by_experiment)
    return name + (f" (did you mean {' or '.join(near)}?)" if near else "")


def resolve(state: pd.DataFrame, names: Iterable[str]) -> list[Target]:
    """Turn ids into targets: a jump id, or an experiment id for all its current jumps. Every id that
    is neither is refused, all of them in one message, each with the close ids it may have meant."""
    grouped: dict[str, list[str]] = {}
    for jump_id, experiment_id in zip(state.jump_id.tolist(), state.experiment_id.tolist()):
        grouped.setdefault(experiment_id, []).append(jump_id)
    by_experiment = {e: tuple(ids) for e, ids in grouped.items()}
    jump_ids = set(state.jump_id.tolist())
    targets, unknown = [], []
    for raw in names:
        name = raw.strip()
        if name in jump_ids:
            targets.append(Target(name, (name,), False))
        elif name in by_experiment:
            targets.append(Target(name, by_experiment[name], True))
        else:
            unknown.append(_unknown(name, by_experiment, jump_ids))
    if unknown:
        raise HopstudyError(f"no such jump or experiment: {', '.join(unknown)} (ids are EXPERIMENT_ID or"
                            " EXPERIMENT_ID/JUMP_INDEX; see `hopstudy review --list`)")
    return targets


def decide_many(wh: Warehouse, decision: str, names: Iterable[str], by: str, reason: str | None = None,
                method: str = "manual") -> BulkDecision:
    """Accept or reject (or, with `reset`, send back to pending) every jump the ids name: jump ids and
    whole experiments, in one transaction. A rejection needs a reason; a reset leaves the history and
    writes nothing for jumps already pending."""
    if decision not in ("accepted", "rejected", "reset"):
        raise HopstudyError(f"{decision}: unknown decision (accepted, rejected or reset)")
    if method not in METHODS:
        raise HopstudyError(f"{method}: unknown decision method (one of {', '.join(METHODS)})")
    who = _who(by)
    reason = reason.strip() if reason and reason.strip() else None
    names = list(names)
    if decision == "rejected" and reason is None:
        raise HopstudyError(f"{', '.join(names)}: a rejection needs a reason (--reason TEXT)")
    targets = resolve(jumps_sql.review_ids(wh), names)
    at = _now()
    written, unchanged = jumps_sql.decide_in_bulk(
        wh, [t.name for t in targets if not t.is_experiment], [t.name for t in targets if t.is_experiment],
        decision, reason, who, method, at)
    return BulkDecision(decision, tuple(targets), written, unchanged, who, at, reason)


def check_conflicts(accept: Iterable[str], reject: Iterable[str], reset: Iterable[str]) -> None:
    """Refuse one id named for two opposite actions in the same command."""
    groups = {"--accept": set(accept), "--reject": set(reject), "--reset": set(reset)}
    names = list(groups)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            both = sorted(groups[a] & groups[b])
            if both:
                raise HopstudyError(f"{', '.join(both)}: named with both {a} and {b}")


def review_queue(wh: Warehouse, *, pending: bool = False, decided: bool = False, flagged: bool = False,
                 experiment: str | None = None) -> pd.DataFrame:
    """Current jumps, pending ones first (then accepted / rejected), with their queue position.
    The filters combine: only pending, only decided, only flagged (any automatic flag, whatever the
    decision), one experiment (an unknown id is refused, with the close ids)."""
    if pending and decided:
        raise HopstudyError("a jump is either pending or decided: choose one of --pending, --decided")
    if experiment is None:
        frame = jumps_sql.jumps_frame(wh)
        frame.insert(0, "position", np.arange(1, len(frame) + 1))
    else:
        frame = jumps_sql.jumps_frame(wh, experiment)
        if frame.empty:
            near = _close(experiment, set(jumps_sql.review_ids(wh).experiment_id.tolist()))
            raise HopstudyError(f"{experiment}: no such experiment among the jumps"
                                + (f" (did you mean {' or '.join(near)}?)" if near else ""))
        frame.insert(0, "position", np.arange(1, len(frame) + 1))
    if pending:
        frame = frame[frame.decision == "pending"]
    if decided:
        frame = frame[frame.decision != "pending"]
    if flagged:
        frame = frame[frame.auto_flags.fillna("") != ""]
    return frame.reset_index(drop=True)


def experiment_days(wh: Warehouse, experiment_ids: Iterable[str]) -> dict[str, dict]:
    """Per experiment the day it belongs to, for grouping the queue: the plan's day and the run date
    from the sheet where ingested, else the day number in a `Dnn-Enn` id, else none."""
    known = jumps_sql.experiment_days(wh)
    out = {}
    for e in experiment_ids:
        day, date = known.get(e, (None, None))
        if day is None:
            m = re.match(r"^D(\d+)-", e)
            day = int(m.group(1)) if m else None
        out[e] = {"day": day, "date": date}
    return out


def review_progress(wh: Warehouse) -> dict[str, int]:
    """How many current jumps are pending, accepted and rejected."""
    counts = jumps_sql.decision_counts(wh)
    out = {k: counts.get(k, 0) for k in ("pending", "accepted", "rejected")}
    out["total"] = sum(counts.values())
    return out


def decision_history(wh: Warehouse, jump_id: str) -> pd.DataFrame:
    """All decisions ever made on this jump id, oldest first, with whether each is on today's signal."""
    row = _current(wh, jump_id)
    hist = jumps_sql.decision_history(wh, jump_id)
    hist["on_current_signal"] = hist.signal_sha256 == row["signal_sha256"]
    return hist


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _when(x) -> str | None:
    if x is None or (isinstance(x, float) and math.isnan(x)) or x is pd.NaT:
        return None
    return pd.Timestamp(x).isoformat()


def jump_trace(wh: Warehouse, jump_id: str, margin_s: float = TRACE_MARGIN_S) -> dict:
    """What the review page draws for one jump: the window's samples plus a margin, the detected
    events, the flags, the apex zoom (samples near the apex and the fitted flight parabola), the
    decision in force and the history. Plain JSON-ready values (NaN becomes None)."""
    row = _current(wh, jump_id)
    t_rel = _num(row["t_release_s"])
    t_end = _num(row["t_catch_s"]) or (_num(row["t_bottom_s"]) or t_rel) + 0.8
    trace = jumps_sql.pot_trace(wh, row["source_sha256"], t_rel - margin_s, t_end + margin_s)
    t, h = trace["t_s"], trace["com_m"]
    events = []
    for name in ("release", "touchdown", "bottom", "liftoff", "apex", "catch"):
        at = _num(row[f"t_{name}_s"])
        if at is None or t.size == 0:
            continue
        height = _num(row["apex_m"]) if name == "apex" else float(np.interp(at, t, h))
        events.append({"name": name, "t_s": at, "com_m": height})
    apex = None
    t_apex, t_lo, t_catch = _num(row["t_apex_s"]), _num(row["t_liftoff_s"]), _num(row["t_catch_s"])
    if t_apex is not None:
        near = (t >= t_apex - APEX_ZOOM_S) & (t <= t_apex + APEX_ZOOM_S)
        fit = flight_parabola(t, h, t_lo, t_catch) if t_lo is not None and t_catch is not None else None
        apex = {
            "t_s": t_apex, "apex_m": _num(row["apex_m"]),
            "samples": {"t_s": t[near].tolist(), "com_m": h[near].tolist()},
            "fit": None if fit is None else {"t_s": fit[0].tolist(), "com_m": fit[1].tolist()},
        }
    hist = jumps_sql.decision_history(wh, jump_id)
    return {
        "jump_id": jump_id,
        "experiment_id": row["experiment_id"],
        "jump_index": int(row["jump_index"]),
        "signal_sha256": row["signal_sha256"],
        "auto_flags": [f for f in (row["auto_flags"] or "").split(",") if f],
        "note": row["note"] if isinstance(row["note"], str) else None,
        "decision": row["decision"],
        "decided_by": row["decided_by"] if isinstance(row["decided_by"], str) else None,
        "decided_at": _when(row["decided_at"]),
        "reason": row["reason"] if isinstance(row["reason"], str) else None,
        "window": {"t_from_s": t_rel, "t_to_s": t_end},
        "samples": {"t_s": t.tolist(), "com_m": h.tolist()},
        "events": events,
        "apex": apex,
        "measures": {k: _num(row[k]) for k in ("apex_m", "flight_s", "stance_s", "touchdown_speed_m_per_s",
                                                 "rise_m", "ballistic_rise_m")},
        "history": [
            {"decision": r.decision, "reason": r.reason, "decided_by": r.decided_by,
             "decided_at": _when(r.decided_at), "method": r.method,
             "on_current_signal": r.signal_sha256 == row["signal_sha256"]}
            for r in hist.itertuples(index=False)
        ],
    }
