"""Commands of the foundation: protocol check, plan, sql."""

from __future__ import annotations

import csv
import decimal
import io
import json
import math
from pathlib import Path
from typing import Annotated

import typer

from hopstudy.cli.common import WarehouseOpt, app, err, out, protocol_app, stage, with_warehouse

# `hopstudy sql` limits: enough for any table an analyst reads on screen or pipes to a script, small enough
# that a runaway query stops long before it takes the machine.
SQL_ROW_LIMIT = 10_000
SQL_TIMEOUT_S = 30.0
SQL_MEMORY_LIMIT = "1GB"


@protocol_app.command("check")
def protocol_check(file: Annotated[Path, typer.Argument(help="Protocol TOML file.")]) -> None:
    """Validate a protocol and list its conditions with converted stiffness and damping.

    Example: hopstudy protocol check protocols/roberts-koditschek-2021.toml
    """
    from hopstudy.protocol import load_protocol

    p = stage(lambda: load_protocol(file))
    conds = p.conditions()
    out.print(f"{file}: ok — {p.study.name}, version {p.protocol_id} (sha256 {p.sha256})")
    out.print(f"{len(conds)} conditions; {p.experiment.jumps} jumps per experiment, {p.experiment.duration_min:g} min;"
              f" at least {p.schedule.min_experiments_per_condition} per condition;"
              f" energy at {p.battery.conversion_voltage_v:g} V")
    from rich.table import Table

    table = Table("condition_id", "foot_radius_m", "ext. gain", "k (N/m)", "controller", "AD gain", "d_AD (kg/s)")
    for c in conds:
        table.add_row(c.condition_id, f"{c.foot_radius_m:g}", f"{c.extension_gain:g}",
                      f"{c.extension_stiffness_n_per_m:.2f}", c.controller,
                      "" if c.ad_gain is None else f"{c.ad_gain:g}",
                      "" if c.ad_coefficient_kg_per_s is None else f"{c.ad_coefficient_kg_per_s:.2f}")
    out.print(table)


@app.command()
def plan(
    protocol: Annotated[Path, typer.Argument(help="Protocol TOML file.")],
    days: Annotated[int, typer.Option("--days", help="Number of experiment days.")],
    per_day: Annotated[int, typer.Option("--per-day", help="Experiments per day.")],
    order: Annotated[str, typer.Option("--order", help="Within-day order: random, block or auto.")] = "auto",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the randomisation.")] = 0,
    per_condition: Annotated[
        int | None, typer.Option("--per-condition", help="Target experiments per condition (>= the protocol's).")
    ] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the run sheet.")] = Path("reports/run-sheets"),
    replan_from: Annotated[
        str | None, typer.Option("--replan", help="Re-plan this stored plan from --from-day on, keeping earlier days.")
    ] = None,
    from_day: Annotated[int | None, typer.Option("--from-day", help="First day to plan anew (with --replan).")] = None,
    warehouse: WarehouseOpt = None,
) -> None:
    """Plan a study and write its run sheet (HTML and CSV); prints the run sheet's path.

    Example: hopstudy plan protocols/roberts-koditschek-2021.toml --days 25 --per-day 12 --order auto --seed 7

    After deviations: hopstudy plan PROTOCOL --replan P1234567890 --from-day 9 --days 18 --per-day 12 --seed 8
    (days 1-8 stay as they ran; --days counts the new days).
    """
    from hopstudy.plan import plan_study
    from hopstudy.protocol import load_protocol

    def run():
        proto = load_protocol(protocol)
        return with_warehouse(warehouse, lambda wh: plan_study(
            wh, proto, days, per_day, order, seed, per_condition, out_dir, replan_from, from_day, protocol))

    result = stage(run)
    out.print(f"plan {result.plan.plan_id}: {len(result.plan.slots)} experiments over {result.plan.days} days"
              f" ({'stored' if result.stored else 'already stored'} in {result.warehouse_path})")
    out.print(f"run sheet: {result.html_path}")
    out.print(f"run sheet (CSV): {result.csv_path}")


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
    from hopstudy.store.query import read_only_query

    if fmt not in ("table", "csv", "json"):
        stage(lambda: (_ for _ in ()).throw(HopstudyError(f"sql: --format must be table, csv or json, not {fmt!r}")))
    res = stage(lambda: read_only_query(warehouse, query, row_limit=limit, timeout_s=timeout_s,
                                                   memory_limit=memory_limit))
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


@app.command("export")
def export_cmd(
    directory: Annotated[Path, typer.Argument(help="Folder to write the Parquet files into.")],
    warehouse: WarehouseOpt = None,
) -> None:
    """Write every warehouse table to Parquet (one file per table) into a new folder, plus a manifest with
    the schema version and each file's row count, SHA-256 and row fingerprint.

    Example: hopstudy export exports/2021-03
    """
    from hopstudy.store.transfer import export_warehouse

    rep = stage(lambda: with_warehouse(warehouse, lambda wh: export_warehouse(wh, directory), read_only=True))
    out.print(f"exported {len(rep.tables)} tables ({sum(rep.tables.values())} rows, schema {rep.schema_version})"
              f" to {rep.directory}")


@app.command("import")
def import_cmd(
    directory: Annotated[Path, typer.Argument(help="A folder written by `hopstudy export`.")],
    warehouse: WarehouseOpt = None,
) -> None:
    """Rebuild a warehouse from a Parquet export into a new warehouse file, after checking every table's
    file, SHA-256, row count and row fingerprint against the export's manifest.

    Example: hopstudy import exports/2021-03 --warehouse warehouse/copy.duckdb
    """
    from hopstudy.store import default_warehouse_path
    from hopstudy.store.transfer import import_warehouse

    rep = stage(lambda: import_warehouse(warehouse or default_warehouse_path(), directory))
    out.print(f"imported {len(rep.tables)} tables ({sum(rep.tables.values())} rows) from {rep.directory}")


@app.command()
def status(
    fmt: Annotated[str, typer.Option("--format", help="table or json.")] = "table",
    warehouse: WarehouseOpt = None,
) -> None:
    """What is planned, run, ingested, damaged, pending review and stale.

    Example: hopstudy status --format json
    """
    from hopstudy.status import study_status

    st = stage(lambda: with_warehouse(warehouse, study_status, read_only=True))
    if fmt == "json":
        typer.echo(json.dumps({"warehouse": st.warehouse, **st.sections, "analysis_stale": st.analysis_stale},
                              default=str))
    else:
        for line in st.lines():
            out.print(line, markup=False)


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
