"""`hopstudy sql "SELECT ..."`: read-only SQL on the warehouse, as a table, CSV or JSON."""

from __future__ import annotations

import csv
import decimal
import io
import json
import math
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, err, say_warehouse

# `hopstudy sql` limits: enough for any table an analyst reads on screen or pipes to a script, small enough
# that a runaway query stops long before it takes the machine.
SQL_ROW_LIMIT = 10_000
SQL_TIMEOUT_S = 30.0
SQL_MEMORY_LIMIT = "1GB"


@app.command()
def sql(
    query: Annotated[str, typer.Argument(help="SELECT statement(s) to run.")],
    fmt: Annotated[str, typer.Option("--format", help="table, csv or json.")] = "table",
    limit: Annotated[int, typer.Option("--limit", help="At most this many rows; a note on stderr says when"
                                       " rows were cut.")] = SQL_ROW_LIMIT,
    timeout_s: Annotated[float, typer.Option("--timeout", help="Seconds before a running query is stopped.")
                         ] = SQL_TIMEOUT_S,
    memory_limit: Annotated[str, typer.Option("--memory-limit", help="Memory the query may use (DuckDB's"
                                              " limit; the process may use twice that on top).")
                            ] = SQL_MEMORY_LIMIT,
    warehouse: WarehouseOpt = None,
) -> None:
    """Query the warehouse read-only: queries only, no file or network access, limited rows, memory and time.

    Example: hopstudy sql "SELECT code, count(*) FROM plan_slots JOIN conditions USING (condition_id) GROUP BY 1"
    """
    from hopstudy.errors import HopstudyError
    from hopstudy.pipeline import locate_warehouse
    from hopstudy.store.query import read_only_query

    if fmt not in ("table", "csv", "json"):
        raise HopstudyError(f"sql: --format must be table, csv or json, not {fmt!r}")
    path = locate_warehouse(warehouse)
    res = read_only_query(path, query, row_limit=limit, timeout_s=timeout_s, memory_limit=memory_limit)
    say_warehouse(path)
    if res.cut_at is not None:
        err.print(f"sql: rows cut at {res.cut_at} (--limit); the query has more", markup=False)
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(res.columns)
        writer.writerows([_csv_cell(v) for v in row] for row in res.rows)
        typer.echo(buf.getvalue(), nl=False)
    elif fmt == "json":
        records = [{c: _json_value(v) for c, v in zip(res.columns, row)} for row in res.rows]
        typer.echo(json.dumps(records, default=str, allow_nan=False))
    else:
        typer.echo(_plain_table(res))


def _json_value(value):
    """JSON-ready: NaN and infinities become null, lists recurse, dates and decimals become text."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (list, tuple)):
        return [_json_value(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _json_value(v) for k, v in value.items()}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, decimal.Decimal):
        return float(value)
    return str(value)


def _csv_cell(value) -> str:
    """A CSV field: lists and structs as JSON (nothing elided), NULL and NaN as empty."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(_json_value(value), default=str)
    return str(value)


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        shown = ", ".join(_cell(v) for v in value[:3])
        return f"[{shown}{', ...' if len(value) > 3 else ''}] ({len(value)})"
    return str(value)


_NUMERIC = ("TINYINT", "SMALLINT", "INTEGER", "BIGINT", "HUGEINT", "UTINYINT", "USMALLINT", "UINTEGER", "UBIGINT",
            "FLOAT", "DOUBLE", "DECIMAL")


def _plain_table(res) -> str:
    """Aligned text columns, nothing cut: wide results stay readable when piped or paged."""
    cols = list(res.columns)
    rows = [[_cell(v) for v in row] for row in res.rows]
    widths = [max([len(c)] + [len(r[i]) for r in rows]) for i, c in enumerate(cols)]
    numeric = [t.upper().startswith(_NUMERIC) for t in res.types]

    def fmt(values):
        return "  ".join(v.rjust(w) if num else v.ljust(w) for v, w, num in zip(values, widths, numeric)).rstrip()

    lines = [fmt(cols), "  ".join("-" * w for w in widths)] + [fmt(r) for r in rows]
    lines.append(f"({len(rows)} rows)")
    return "\n".join(lines)
