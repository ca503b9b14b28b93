"""Read-only SQL for analysts (`hopstudy sql`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import duckdb

from hopstudy.errors import HopstudyError
from hopstudy.store.db import Warehouse

_READ_TYPES = {"SELECT", "EXPLAIN", "PRAGMA"}


@dataclass(frozen=True)
class QueryResult:
    """Rows of the last statement as plain Python values (lists stay lists, NULL is None)."""

    columns: tuple[str, ...]
    types: tuple[str, ...]
    rows: list[tuple]


def read_only_query(path: str | Path | None, sql: str) -> QueryResult:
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
            description = result.description or []
            rows = result.fetchall() if description else []
            return QueryResult(tuple(d[0] for d in description), tuple(str(d[1]) for d in description), rows)
        except duckdb.Error as exc:
            raise HopstudyError(f"sql: {str(exc).splitlines()[0]}") from exc
