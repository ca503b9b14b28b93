"""Decisions on flagged charges.

A charge whose counter and integrated current disagree, that is zero or near zero, or that ended far
from the storage voltage is flagged at ingest and excluded from the energy tables until a person
accepts it (a passive-draw calibration point with such a charge is out of the fit the same way, and a
decision re-fits the calibrations that name the log). A decision is appended (never overwritten) with who, when and why, tied to the charger
log's SHA-256 and to the flag it was made on: the same bytes keep their decision, changed bytes or a
changed flag make the charge pending again while the old decision stays in the history. A charge that
no current sheet row or calibration point names is listed apart and is not pending review (its
decisions stay in force for its bytes, for when a sheet names it again).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from hopstudy.errors import HopstudyError
from hopstudy.store import charge_sql
from hopstudy.store.db import Warehouse


@dataclass(frozen=True)
class ChargeDecision:
    charger_sha256: str
    path: str
    decision: str
    reason: str
    decided_by: str
    decided_at: datetime
    flag_reason: str
    passive_refitted: tuple[str, ...] = ()


def _charge(wh: Warehouse, path_or_sha: str) -> pd.Series:
    text = (path_or_sha or "").strip()
    hits = charge_sql.charges_matching(wh, text)
    if hits.empty and text and Path(text).exists():
        hits = charge_sql.charges_matching(wh, str(Path(text).resolve()))
    if hits.empty:
        raise HopstudyError(f"{text}: no current charger log has this path or SHA-256"
                            " (see `hopstudy review --list-charges`)")
    if hits["charger_sha256"].nunique() > 1:
        raise HopstudyError(f"{text}: matches {hits['charger_sha256'].nunique()} charger logs; give more of the SHA-256")
    row = hits.iloc[0]
    if row["flag_reason"] is None or pd.isna(row["flag_reason"]):
        raise HopstudyError(f"{row['path']}: this charge is not flagged; there is nothing to decide")
    return row


def _decide(wh: Warehouse, path_or_sha: str, decision: str, by: str, reason: str) -> ChargeDecision:
    who = (by or "").strip()
    if not who:
        raise HopstudyError("a decision needs the reviewer's name (--by NAME)")
    why = (reason or "").strip()
    if not why:
        raise HopstudyError(f"{path_or_sha}: a decision on a flagged charge needs a reason (--reason TEXT)")
    from hopstudy.ingest_stage import refit_passive_naming

    row = _charge(wh, path_or_sha)
    at = datetime.now(UTC)
    with wh.transaction():
        charge_sql.insert_charge_decision(wh, charger_sha256=row["charger_sha256"], decision=decision, reason=why,
                                          decided_by=who, decided_at=at, flag_reason=row["flag_reason"])
        refitted = refit_passive_naming(wh, row["charger_sha256"])
    return ChargeDecision(row["charger_sha256"], row["path"], decision, why, who, at, row["flag_reason"],
                          tuple(refitted))


def accept_charge(wh: Warehouse, path_or_sha: str, by: str, reason: str) -> ChargeDecision:
    """Accept a flagged charge: it counts in the energy tables (the reason is required)."""
    return _decide(wh, path_or_sha, "accepted", by, reason)


def reject_charge(wh: Warehouse, path_or_sha: str, by: str, reason: str) -> ChargeDecision:
    """Reject a flagged charge: it stays out of the energy tables (the reason is required)."""
    return _decide(wh, path_or_sha, "rejected", by, reason)


def flagged_charges(wh: Warehouse) -> pd.DataFrame:
    """Every current flagged charge with both numbers, the decision in force and `in_use`: the ones a
    current sheet row or calibration point names first (pending first among them)."""
    return charge_sql.flagged_charges(wh)
