"""The warehouse as Parquet files (one per table, plus the schema version) and back.

The Parquet folder is what a bigger engine (Spark, Trino, DuckDB elsewhere) reads when a lab
outgrows one machine; `import_warehouse` rebuilds an identical warehouse from it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from hopstudy import __version__
from hopstudy.errors import HopstudyError
from hopstudy.store.db import Warehouse

MANIFEST = "hopstudy-export.json"


@dataclass(frozen=True)
class TransferReport:
    directory: Path
    schema_version: int
    tables: dict[str, int]


def _tables(wh: Warehouse) -> list[str]:
    """Base tables in creation order (so referenced tables come before the tables that refer to them)."""
    rows = wh.con.execute(
        "SELECT table_name FROM duckdb_tables() WHERE NOT internal AND NOT temporary AND schema_name = 'main'"
        " AND database_name = current_database() ORDER BY table_oid"
    ).fetchall()
    return [r[0] for r in rows]


_VIEWS_LEFT_OUT = {"pot_samples"}


def _views(wh: Warehouse) -> list[str]:
    """Public views worth a copy of their own (the raw sample view repeats its table, so it is left out)."""
    rows = wh.con.execute(
        "SELECT view_name FROM duckdb_views() WHERE NOT internal AND NOT temporary AND schema_name = 'main'"
        " AND database_name = current_database() ORDER BY view_name"
    ).fetchall()
    return [r[0] for r in rows if r[0] not in _VIEWS_LEFT_OUT]


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _sql_path(path: Path) -> str:
    return "'" + str(path).replace("'", "''") + "'"


def export_warehouse(wh: Warehouse, directory: str | Path) -> TransferReport:
    """Write every table to `<dir>/<table>.parquet`, the public views to `<dir>/views/<view>.parquet`
    (so other engines get joules per jump and review decisions without hopstudy's SQL), and a
    manifest with the schema version and row counts."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    counts = {}
    for table in _tables(wh):
        target = out / f"{table}.parquet"
        wh.con.execute(f"COPY {_quote(table)} TO {_sql_path(target)} (FORMAT parquet, COMPRESSION zstd)")
        counts[table] = int(wh.con.execute(f"SELECT count(*) FROM {_quote(table)}").fetchone()[0])
    views = {}
    if _views(wh):
        (out / "views").mkdir(exist_ok=True)
    for view in _views(wh):
        target = out / "views" / f"{view}.parquet"
        wh.con.execute(f"COPY (SELECT * FROM {_quote(view)}) TO {_sql_path(target)} (FORMAT parquet, COMPRESSION zstd)")
        views[view] = int(wh.con.execute(f"SELECT count(*) FROM {_quote(view)}").fetchone()[0])
    manifest = {"format": "hopstudy-parquet-export", "format_version": 1, "schema_version": wh.schema_version(),
                "hopstudy_version": __version__, "tables": counts, "views": views,
                "note": "tables/*.parquet rebuild the warehouse (hopstudy import); views/*.parquet are read-only"
                        " copies of the public views (experiments, jumps, ...) for other engines"}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return TransferReport(out, manifest["schema_version"], counts)


def import_warehouse(wh: Warehouse, directory: str | Path) -> TransferReport:
    """Load an export into an empty warehouse of the same schema version, in one transaction."""
    src = Path(directory)
    manifest_path = src / MANIFEST
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise HopstudyError(f"{manifest_path}: not a hopstudy export ({exc})") from exc
    if manifest.get("format") != "hopstudy-parquet-export":
        raise HopstudyError(f"{manifest_path}: not a hopstudy export")
    if manifest["schema_version"] != wh.schema_version():
        raise HopstudyError(
            f"{manifest_path}: export has schema version {manifest['schema_version']}, this warehouse"
            f" {wh.schema_version()}; import with a hopstudy of the same schema"
        )
    tables = _tables(wh)
    unknown = set(manifest["tables"]) - set(tables)
    if unknown:
        raise HopstudyError(f"{manifest_path}: tables not in this schema: {sorted(unknown)}")
    for table in tables:
        if table == "schema_migrations":
            continue
        if wh.con.execute(f"SELECT count(*) FROM {_quote(table)}").fetchone()[0]:
            raise HopstudyError(f"{wh.path}: warehouse is not empty (table {table} has rows); import into a new file")
    counts = {}
    with wh.transaction() as con:
        for table in tables:
            if table == "schema_migrations" or table not in manifest["tables"]:
                continue
            path = src / f"{table}.parquet"
            if not path.exists():
                raise HopstudyError(f"{path}: missing from the export")
            cols = [r[0] for r in con.execute(f"DESCRIBE {_quote(table)}").fetchall()]
            col_sql = ", ".join(_quote(c) for c in cols)
            con.execute(f"INSERT INTO {_quote(table)} ({col_sql}) SELECT {col_sql} FROM read_parquet({_sql_path(path)})")
            counts[table] = int(con.execute(f"SELECT count(*) FROM {_quote(table)}").fetchone()[0])
            if counts[table] != manifest["tables"][table]:
                raise HopstudyError(f"{path}: holds {counts[table]} rows, the manifest says {manifest['tables'][table]}")
    return TransferReport(src, manifest["schema_version"], counts)


def table_fingerprints(wh: Warehouse) -> dict[str, tuple[int, str]]:
    """Row count and an order-independent hash of every table, to check a round trip."""
    out = {}
    for table in _tables(wh):
        if table == "schema_migrations":
            continue
        n, h = wh.con.execute(
            f"SELECT count(*), coalesce(sum(hash(t)::HUGEINT), 0)::VARCHAR FROM {_quote(table)} t"
        ).fetchone()
        out[table] = (int(n), h)
    return out
