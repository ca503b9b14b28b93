"""The warehouse as Parquet files (one per table, plus a manifest with checksums) and back.

The Parquet folder is what a bigger engine (Spark, Trino, DuckDB elsewhere) reads when a lab
outgrows one machine; `import_warehouse` rebuilds an identical warehouse from it, and only from an
export that checks out: every table of the schema present and nothing else, each file's SHA-256, row
count and row fingerprint as the manifest says. The new warehouse is built in a temporary folder
beside the target and moved into place only when everything matched, so a refused import leaves no
warehouse file behind and never touches an existing one.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import duckdb

from hopstudy import __version__
from hopstudy.errors import HopstudyError, first_line
from hopstudy.store.db import Warehouse, migrations

MANIFEST = "hopstudy-export.json"
FORMAT = "hopstudy-parquet-export"
FORMAT_VERSION = 2  # 2: per-table SHA-256 of the Parquet bytes and a row fingerprint
_MANIFEST_MAX_BYTES = 16 * 2**20
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
_TABLE_FIELDS = {"file": str, "rows": int, "sha256": str, "row_fingerprint": str}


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


def _sql_str(text: str | Path) -> str:
    return "'" + str(text).replace("'", "''") + "'"


def _columns(con: duckdb.DuckDBPyConnection, relation: str) -> list[tuple[str, str]]:
    """(name, type) of a table or of `SELECT * FROM <relation>`."""
    return [(r[0], r[1]) for r in con.execute(f"DESCRIBE SELECT * FROM {relation}").fetchall()]


def row_fingerprint(con: duckdb.DuckDBPyConnection, table: str) -> str:
    """SHA-256 over a table's rows in a canonical order, independent of the order they are stored in.

    Each row becomes JSON of its named values (time stamps with a zone as microseconds since the epoch,
    so the session's time zone cannot change the text) and is hashed; the row hashes are sorted, the
    sorted hashes of each group sharing their first three hex digits are hashed together, and the 4,096
    or fewer group hashes, in order, give the fingerprint (no single string holds every row)."""
    cols = _columns(con, _quote(table))
    fields = ", ".join(
        f"{_sql_str(name)}: " + (f"epoch_us({_quote(name)})" if kind.startswith("TIMESTAMP WITH TIME ZONE")
                                 else _quote(name))
        for name, kind in cols
    )
    return con.execute(
        f"WITH r AS (SELECT sha256(to_json({{{fields}}})) AS h FROM {_quote(table)}),"
        " g AS (SELECT left(h, 3) AS k, sha256(string_agg(h, '' ORDER BY h)) AS gh FROM r GROUP BY k)"
        " SELECT sha256(coalesce(string_agg(k || gh, '' ORDER BY k), '')) FROM g"
    ).fetchone()[0]


def _file_sha256(path: Path) -> str:
    """SHA-256 of a regular file's bytes (a FIFO or device would never end, so it is refused first)."""
    if not path.is_file():
        raise HopstudyError(f"{path}: not a regular file")
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(2**20), b""):
            digest.update(block)
    return digest.hexdigest()


def export_warehouse(wh: Warehouse, directory: str | Path) -> TransferReport:
    """Write every table to `<dir>/<table>.parquet`, the public views to `<dir>/views/<view>.parquet`
    (so other engines get joules per jump and review decisions without hopstudy's SQL), and a manifest
    with the schema version and, per file, its row count and SHA-256 (tables also a row fingerprint).

    The folder must be new or empty: stale files from an older export would make it refuse to import.
    The manifest is written last, so an export that stopped part way cannot be imported."""
    out = Path(directory)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise HopstudyError(f"{out}: export folder exists and is not empty; export into a new folder")
    try:
        return _export(wh, out)
    except (duckdb.Error, OSError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else first_line(exc)
        raise HopstudyError(f"{out}: export stopped part way ({reason}); it has no manifest, delete it") from exc


def _export(wh: Warehouse, out: Path) -> TransferReport:
    out.mkdir(parents=True, exist_ok=True)
    tables = {}
    for table in _tables(wh):
        target = out / f"{table}.parquet"
        wh.con.execute(f"COPY {_quote(table)} TO {_sql_str(target)} (FORMAT parquet, COMPRESSION zstd)")
        tables[table] = {
            "file": target.name,
            "rows": int(wh.con.execute(f"SELECT count(*) FROM {_quote(table)}").fetchone()[0]),
            "sha256": _file_sha256(target),
            "row_fingerprint": row_fingerprint(wh.con, table),
        }
    views = {}
    if _views(wh):
        (out / "views").mkdir(exist_ok=True)
    for view in _views(wh):
        target = out / "views" / f"{view}.parquet"
        wh.con.execute(f"COPY (SELECT * FROM {_quote(view)}) TO {_sql_str(target)} (FORMAT parquet, COMPRESSION zstd)")
        views[view] = {"file": f"views/{target.name}",
                       "rows": int(wh.con.execute(f"SELECT count(*) FROM {_quote(view)}").fetchone()[0]),
                       "sha256": _file_sha256(target)}
    manifest = {"format": FORMAT, "format_version": FORMAT_VERSION, "schema_version": wh.schema_version(),
                "hopstudy_version": __version__, "tables": tables, "views": views,
                "note": "<table>.parquet files rebuild the warehouse (hopstudy import checks each file's sha256, rows"
                        " and row_fingerprint); views/*.parquet are read-only copies of the public views"
                        " (experiments, jumps, ...) for other engines"}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return TransferReport(out, manifest["schema_version"], {t: e["rows"] for t, e in tables.items()})


def _read_manifest(src: Path) -> dict:
    path = src / MANIFEST
    if not src.is_dir():
        raise HopstudyError(f"{src}: not a folder (give the folder `hopstudy export` wrote)")
    if not path.exists():
        raise HopstudyError(f"{path}: missing; {src} is not a hopstudy export")
    if not path.is_file():
        raise HopstudyError(f"{path}: not a regular file")
    if path.stat().st_size > _MANIFEST_MAX_BYTES:
        raise HopstudyError(f"{path}: {path.stat().st_size} bytes, too large for a manifest")
    try:
        manifest = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise HopstudyError(f"{path}: not UTF-8 text (byte {exc.start})") from exc
    except json.JSONDecodeError as exc:
        raise HopstudyError(f"{path}:{exc.lineno}: not JSON ({exc.msg})") from exc
    except RecursionError as exc:
        raise HopstudyError(f"{path}: JSON nested too deeply") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise HopstudyError(f"{path}: not a hopstudy export manifest (no \"format\": \"{FORMAT}\")")
    version = manifest.get("format_version")
    if version != FORMAT_VERSION:
        raise HopstudyError(
            f"{path}: export format version {version!r}, this hopstudy reads {FORMAT_VERSION}"
            + ("; exports of version 1 carry no checksums: export again" if version == 1 else ""))
    return manifest


def _check_manifest(src: Path, manifest: dict, schema_tables: list[str]) -> dict[str, dict]:
    """The manifest's table entries, once they name exactly this schema's tables with every field."""
    path = src / MANIFEST
    want = max(m.version for m in migrations())
    got = manifest.get("schema_version")
    if "schema_version" not in manifest:
        raise HopstudyError(f"{path}: field \"schema_version\" missing")
    if type(got) is not int:
        raise HopstudyError(f"{path}: \"schema_version\" must be a whole number, not {got!r}")
    if got != want:
        raise HopstudyError(f"{path}: export has schema version {got}, this hopstudy {want};"
                            " import with a hopstudy of the same schema")
    tables = manifest.get("tables")
    if not isinstance(tables, dict):
        raise HopstudyError(f"{path}: \"tables\" must map each table to its file, rows and checksums")
    missing = [t for t in schema_tables if t not in tables]
    if missing:
        raise HopstudyError(f"{path}: the export lacks table{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
                            f" (the manifest lists {len(tables)} of the schema's {len(schema_tables)} tables)")
    unknown = sorted(set(tables) - set(schema_tables))
    if unknown:
        raise HopstudyError(f"{path}: table{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}"
                            f" not in schema {want}")
    for table in schema_tables:
        entry = tables[table]
        if not isinstance(entry, dict):
            raise HopstudyError(f"{path}: table {table}: entry must be an object with {', '.join(_TABLE_FIELDS)}")
        for field, kind in _TABLE_FIELDS.items():
            value = entry.get(field)
            if field not in entry:
                raise HopstudyError(f"{path}: table {table}: field \"{field}\" missing")
            if type(value) is not kind or (kind is int and value < 0):
                raise HopstudyError(f"{path}: table {table}: field \"{field}\" is {value!r}")
        if entry["file"] != f"{table}.parquet":
            raise HopstudyError(f"{path}: table {table}: file must be {table}.parquet, not {entry['file']!r}")
        for field in ("sha256", "row_fingerprint"):
            if not _HEX64.match(entry[field]):
                raise HopstudyError(f"{path}: table {table}: \"{field}\" is not 64 lower-case hex digits")
    return tables


def _check_files(src: Path, tables: dict[str, dict]) -> None:
    """Exactly the manifest's Parquet files in the folder, each with the SHA-256 it lists."""
    listed = {entry["file"] for entry in tables.values()}
    for path in sorted(src.glob("*.parquet")):
        if path.name not in listed:
            raise HopstudyError(f"{path}: in the export folder but not in its manifest (no such table in"
                                " the export); remove it or export again")
    for table, entry in tables.items():
        path = src / entry["file"]
        if not path.exists() and not path.is_symlink():
            raise HopstudyError(f"{path}: missing from the export (table {table})")
        if _file_sha256(path) != entry["sha256"]:
            raise HopstudyError(f"{path}: SHA-256 differs from the manifest's (table {table} was changed or"
                                " damaged after export)")


def _load_table(con: duckdb.DuckDBPyConnection, table: str, path: Path, entry: dict) -> int:
    """Insert one verified file into its (empty) table; columns, row count and fingerprint must match."""
    into = table if table != "schema_migrations" else "exported_schema_migrations"
    if into != table:  # the new warehouse keeps its own; the export's is checked in a scratch copy
        con.execute(f"CREATE TEMP TABLE {into} AS SELECT * FROM schema_migrations LIMIT 0")
    want = _columns(con, _quote(into))
    try:
        got = _columns(con, f"read_parquet({_sql_str(path)})")
    except duckdb.Error as exc:
        raise HopstudyError(f"{path}: not a readable Parquet file ({first_line(exc)})") from exc
    if got != want:
        diff = next(((w, g) for w, g in zip(want, got) if w != g), None)
        detail = (f"column {diff[1][0]} {diff[1][1]} where table {table} has {diff[0][0]} {diff[0][1]}" if diff
                  else f"{len(got)} columns where table {table} has {len(want)}")
        raise HopstudyError(f"{path}: columns do not match the schema: {detail}")
    col_sql = ", ".join(_quote(c) for c, _ in want)
    try:
        con.execute(f"INSERT INTO {_quote(into)} ({col_sql}) SELECT {col_sql} FROM read_parquet({_sql_str(path)})")
    except duckdb.Error as exc:
        raise HopstudyError(f"{path}: cannot load into table {table} ({first_line(exc)})") from exc
    rows = int(con.execute(f"SELECT count(*) FROM {_quote(into)}").fetchone()[0])
    if rows != entry["rows"]:
        raise HopstudyError(f"{path}: holds {rows} rows, the manifest says {entry['rows']} (table {table})")
    if row_fingerprint(con, into) != entry["row_fingerprint"]:
        raise HopstudyError(f"{path}: row fingerprint differs from the manifest's (table {table}: values changed"
                            " after export)")
    return rows


def import_warehouse(target: str | Path, directory: str | Path) -> TransferReport:
    """Rebuild a warehouse at `target` (which must not exist yet) from a verified export.

    Everything that can be checked without a database is checked first (manifest, file list, SHA-256 of
    each file); then the tables are loaded into a new warehouse in a temporary folder beside the target,
    each checked for columns, row count and row fingerprint, and the file is moved to `target` last."""
    src, target = Path(directory), Path(target)
    try:
        return _import(src, target)
    except OSError as exc:  # unreadable file, no room beside the target, ...
        raise HopstudyError(f"{exc.filename or target}: {exc.strerror or exc}") from exc


def _import(src: Path, target: Path) -> TransferReport:
    if target.exists() or target.is_symlink():
        raise HopstudyError(f"{target}: already exists; import builds a new warehouse (give a new --warehouse)")
    manifest = _read_manifest(src)
    with Warehouse.open(":memory:") as schema:
        schema_tables = _tables(schema)
    tables = _check_manifest(src, manifest, schema_tables)
    _check_files(src, tables)

    made_parent = not target.parent.exists()
    target.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".import", dir=target.parent))
    try:
        counts = {}
        with Warehouse.open(scratch / target.name) as wh, wh.transaction() as con:
            for table in schema_tables:
                counts[table] = _load_table(con, table, src / tables[table]["file"], tables[table])
            _advance_sequences(con)
        _move_into_place(scratch / target.name, target)
    except duckdb.Error as exc:  # the disk filling up under the new warehouse, ...
        raise HopstudyError(f"{target}: import stopped, nothing written ({first_line(exc)})") from exc
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
        if made_parent and target.parent.exists() and not any(target.parent.iterdir()):
            target.parent.rmdir()
    counts.pop("schema_migrations", None)
    return TransferReport(src, manifest["schema_version"], counts)


_NEXTVAL = re.compile(r"^nextval\('([A-Za-z_][A-Za-z0-9_]*)'\)$")


def _advance_sequences(con: duckdb.DuckDBPyConnection) -> None:
    """Move each id sequence past the largest id imported into the column it numbers, so the copy's next
    raw file, decision or fit gets a new id (a sequence itself is not part of an export)."""
    defaults = con.execute("SELECT table_name, column_name, column_default FROM duckdb_columns()"
                           " WHERE column_default LIKE 'nextval(%'").fetchall()
    for table, column, default in defaults:
        sequence = _NEXTVAL.match(default)
        if sequence is None:
            continue
        top = con.execute(f"SELECT coalesce(max({_quote(column)}), 0) FROM {_quote(table)}").fetchone()[0]
        con.execute(f"SELECT max(nextval({_sql_str(sequence.group(1))})) FROM range({int(top)})").fetchall()


def _move_into_place(built: Path, target: Path) -> None:
    """Give the built warehouse its name without ever replacing a file that appeared there meanwhile."""
    try:
        os.link(built, target)  # fails if target exists: no clobbering, even against a race
    except FileExistsError as exc:
        raise HopstudyError(f"{target}: appeared while importing; left it alone") from exc
    except OSError:  # a file system without hard links
        if target.exists():
            raise HopstudyError(f"{target}: appeared while importing; left it alone") from None
        os.replace(built, target)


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
