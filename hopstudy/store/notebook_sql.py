"""Reading for the notebook entry (`hopstudy.open`): the contract views and the analysis result tables
as DataFrames, each in a stable row order, from a warehouse opened read-only."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hopstudy.store.db import Warehouse
from hopstudy.store.stats_sql import RESULT_TABLES

if TYPE_CHECKING:
    import pandas as pd

# The contract views and tables of system.md other than the results, with the columns that order them.
CONTRACT = {
    "experiments": ("experiment_id", "run"),
    "jumps": ("experiment_id", "jump_index"),
    "conditions": ("protocol_id", "study_order"),
    "predictions": ("run_id", "point_index"),
    "raw_files": ("ingested_at", "path"),
    "plan_slots": ("plan_id", "day", "slot"),
}
# The result tables of `hopstudy analyze` and the history of its runs.
ANALYSIS_TABLES = (*RESULT_TABLES, "analysis_runs")


def read_contract(wh: Warehouse, name: str) -> pd.DataFrame:
    """Every row of one contract view, ordered by its ids."""
    if name not in CONTRACT:
        raise ValueError(f"not a contract view: {name}")
    present = set(wh.columns(name))
    keys = ", ".join(f'"{c}"' for c in CONTRACT[name] if c in present)
    return wh.con.execute(f'SELECT * FROM "{name}"' + (f" ORDER BY {keys}" if keys else "")).df()


def read_analysis_table(wh: Warehouse, name: str) -> pd.DataFrame:
    """Every row of one analysis table in the order the analysis wrote them (its study order)."""
    if name not in ANALYSIS_TABLES:
        raise ValueError(f"not an analysis table: {name}")
    order = "created_at, analysis_run_id" if name == "analysis_runs" else "rowid"
    return wh.con.execute(f'SELECT * FROM "{name}" ORDER BY {order}').df()
