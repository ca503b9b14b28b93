"""Read-only SQL for analysts (`hopstudy sql`)."""

from __future__ import annotations

from pathlib import Path

import duckdb
import pandas as pd

from hopstudy.errors import HopstudyError
from hopstudy.store.db import Warehouse

_READ_TYPES = {"SELECT", "EXPLAIN", "PRAGMA"}


def read_only_query(path: str | Path | None, sql: str) -> pd.DataFrame:
    """Run one or more read statements on a read-only connection; the last one's rows are returned."""
    try:
        statements = duckdb.connect(":memory:").extract_statements(sql)
    except duckdb.Error as exc:
        raise HopstudyError(f"sql: {str(exc).splitlines()[0]}") from exc
    if not statements:
        raise HopstudyError("sql: no statement given")
    for st in statements:
        kind = st.type.name
        if kind not in _READ_TYPES:
            raise HopstudyError(
                f"sql: refused a {kind} statement: `hopstudy sql` is read-only (use the hopstudy commands to change data)"
            )
    with Warehouse.open(path, read_only=True) as wh:
        try:
            result = None
            for st in statements:
                result = wh.con.execute(st.query)
            return result.df()
        except duckdb.Error as exc:
            raise HopstudyError(f"sql: {str(exc).splitlines()[0]}") from exc
