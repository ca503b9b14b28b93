"""Storage for decisions on flagged charges (`charge_decisions`, append-only) and the `charge_review` view."""

from __future__ import annotations

from datetime import datetime

import pandas as pd

from hopstudy.store.db import Warehouse


def charges_matching(wh: Warehouse, path_or_sha: str) -> pd.DataFrame:
    """Current charges whose log SHA-256 is (or starts with) the text, or whose path is it."""
    return wh.query_df(
        "SELECT * FROM charge_review WHERE charger_sha256 = ? OR (length(?) >= 8 AND starts_with(charger_sha256, ?))"
        " OR path = ? ORDER BY path", [path_or_sha, path_or_sha, path_or_sha.lower(), path_or_sha])


def insert_charge_decision(wh: Warehouse, *, charger_sha256: str, decision: str, reason: str, decided_by: str,
                           decided_at: datetime, flag_reason: str) -> int:
    return int(wh.con.execute(
        "INSERT INTO charge_decisions (charger_sha256, decision, reason, decided_by, decided_at, flag_reason)"
        " VALUES (?, ?, ?, ?, ?, ?) RETURNING decision_id",
        [charger_sha256, decision, reason, decided_by, decided_at, flag_reason],
    ).fetchone()[0])


def flagged_charges(wh: Warehouse) -> pd.DataFrame:
    """Every current flagged charge with the decision in force and whether a current sheet row or
    calibration point names it (`in_use`): those in use first, pending first among them."""
    if not wh.has_relation("charge_review"):
        return pd.DataFrame(columns=["charger_sha256", "path", "flag_reason", "counter_mah", "integrated_mah",
                                     "decision", "decided_by", "decided_at", "decision_reason", "in_use"])
    return wh.query_df(
        "SELECT charger_sha256, path, flag_reason, counter_mah, integrated_mah, decision, decided_by, decided_at,"
        " decision_reason, in_use FROM charge_review WHERE flag_reason IS NOT NULL"
        " ORDER BY NOT in_use, decision <> 'pending', path")


def decision_history(wh: Warehouse, charger_sha256: str) -> pd.DataFrame:
    """Every decision ever made on this charger log, oldest first."""
    return wh.query_df("SELECT * FROM charge_decisions WHERE charger_sha256 = ? ORDER BY decided_at, decision_id",
                       [charger_sha256])
