"""DuckDB connection, process locking and versioned migrations.

Every stage reaches DuckDB through a `Warehouse`. Opening one for writing applies the pending
migrations in `migrations/` (files `NNNN_name.sql`, each applied once, recorded in
`schema_migrations`). A second process that finds the file locked waits briefly, then gets
`WarehouseBusy`.
"""

from __future__ import annotations

import functools
import os
import re
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Self

import duckdb

from hopstudy.errors import HopstudyError, WarehouseBusy, WarehouseWriteError, first_line

DEFAULT_PATH = Path("warehouse") / "hopstudy.duckdb"
# DuckDB's error type under the store's name, so a stage can catch a failed statement without importing DuckDB.
DatabaseError = duckdb.Error
_MIGRATION_NAME = re.compile(r"^(\d{4})_([a-z0-9_]+)\.sql$")


def default_warehouse_path() -> Path:
    """`HOPSTUDY_WAREHOUSE` if set; else the nearest `warehouse/hopstudy.duckdb` in the working directory
    or one of its parents (as git finds .git, so a command run inside `raw/2025-06-02` finds the study's
    warehouse); else `warehouse/hopstudy.duckdb` under the working directory, where `plan` makes one."""
    env = os.environ.get("HOPSTUDY_WAREHOUSE")
    if env:
        return Path(env)
    found = nearest_warehouse()
    return found if found is not None else DEFAULT_PATH


def nearest_warehouse(start: Path | None = None) -> Path | None:
    """`warehouse/hopstudy.duckdb` in `start` (default: the working directory) or its nearest parent
    holding one: relative when it is in the working directory itself, else absolute; None when none has."""
    here = Path.cwd() if start is None else Path(start).absolute()
    for folder in (here, *here.parents):
        candidate = folder / DEFAULT_PATH
        if candidate.is_file():
            return DEFAULT_PATH if start is None and folder == here else candidate
    return None


@dataclass(frozen=True)
class Migration:
    version: int
    name: str
    sql: str


def migrations() -> list[Migration]:
    """The packaged migrations in version order."""
    found = []
    for entry in resources.files("hopstudy.store").joinpath("migrations").iterdir():
        m = _MIGRATION_NAME.match(entry.name)
        if m:
            found.append(Migration(int(m.group(1)), m.group(2), entry.read_text(encoding="utf-8")))
    found.sort(key=lambda mig: mig.version)
    versions = [mig.version for mig in found]
    if len(set(versions)) != len(versions):
        raise HopstudyError(f"duplicate migration versions in hopstudy/store/migrations: {versions}")
    return found


@functools.cache
def latest_version() -> int:
    """The highest packaged migration version (from the file names alone)."""
    return max(int(m.group(1)) for entry in resources.files("hopstudy.store").joinpath("migrations").iterdir()
               if (m := _MIGRATION_NAME.match(entry.name)))


def _is_lock_error(exc: Exception) -> bool:
    text = str(exc).lower()
    return "lock" in text and ("conflicting" in text or "could not set" in text)


class Warehouse:
    """One open DuckDB warehouse file (or `:memory:`)."""

    def __init__(self, path: Path, con: duckdb.DuckDBPyConnection, read_only: bool):
        self.path = path
        self.con = con
        self.read_only = read_only
        self._depth = 0

    @classmethod
    def open(
        cls, path: str | Path | None = None, read_only: bool = False, wait_s: float = 3.0,
        config: dict[str, object] | None = None,
    ) -> Warehouse:
        """Open (creating and migrating if needed); wait up to `wait_s` for another process's lock.

        `config` holds DuckDB settings applied as the connection opens (the locked-down `sql` connection)."""
        target = Path(path) if path is not None else default_warehouse_path()
        if str(target) != ":memory:":
            if read_only and not target.exists():
                raise HopstudyError(f"{target}: no warehouse here yet (run `hopstudy plan` first)")
            target.parent.mkdir(parents=True, exist_ok=True)
        deadline = time.monotonic() + wait_s
        while True:
            try:
                con = duckdb.connect(str(target), read_only=read_only, config=config or {})
                break
            except duckdb.Error as exc:
                if not _is_lock_error(exc):
                    raise HopstudyError(f"{target}: cannot open warehouse: {str(exc).splitlines()[0]}") from exc
                if time.monotonic() >= deadline:
                    raise WarehouseBusy(
                        f"{target}: warehouse is busy (another hopstudy process is using it); try again shortly"
                    ) from exc
                time.sleep(0.1)
        wh = cls(target, con, read_only)
        if not read_only:
            wh.migrate()
        elif str(target) != ":memory:" and 0 < wh.schema_version() < latest_version():
            wh.close()
            cls._upgrade(target, wait_s)
            return cls.open(target, read_only=True, wait_s=wait_s, config=config)
        return wh

    @classmethod
    def _upgrade(cls, target: Path, wait_s: float) -> None:
        """Bring a warehouse written by an earlier hopstudy up to this one's schema before a read-only
        command reads it (its views would otherwise not have the columns this code reads); the data
        is not touched. Refused in one line when the file cannot be written now."""
        try:
            cls.open(target, wait_s=wait_s).close()
        except HopstudyError as exc:
            raise HopstudyError(
                f"{target}: the warehouse was written by an earlier hopstudy and must be upgraded to this one's"
                f" schema before it can be read, which failed: {str(exc).splitlines()[0]}") from exc

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.con.close()

    @contextmanager
    def transaction(self) -> Iterator[duckdb.DuckDBPyConnection]:
        """All-or-nothing block; nested use joins the outer transaction."""
        if self._depth:
            self._depth += 1
            try:
                yield self.con
            finally:
                self._depth -= 1
            return
        self.con.execute("BEGIN TRANSACTION")
        self._depth = 1
        try:
            yield self.con
        except BaseException as exc:
            self._depth = 0
            with suppress(duckdb.Error):  # a fatal error already ended it: the original error is the one to show
                self.con.execute("ROLLBACK")
            if isinstance(exc, duckdb.Error):
                raise WarehouseWriteError(f"{self.path}: nothing written: {first_line(exc)}") from exc
            raise
        self._depth = 0
        try:
            self.con.execute("COMMIT")
        except duckdb.Error as exc:  # disk full, file too large, I/O error: nothing was committed
            raise WarehouseWriteError(f"{self.path}: nothing written: {first_line(exc)}") from exc

    @property
    def in_transaction(self) -> bool:
        """Whether a `transaction()` block is open (another connection would not see its writes)."""
        return self._depth > 0

    def has_relation(self, name: str) -> bool:
        """Whether a table or view of this name exists (an older warehouse opened read-only may lack one)."""
        return bool(self.con.execute(
            "SELECT count(*) FROM information_schema.tables WHERE table_name = ?", [name]).fetchone()[0])

    def relations(self) -> set[str]:
        """Names of every table and view (a reader checks a stage's output exists once, not per query)."""
        return {r[0] for r in self.con.execute("SELECT table_name FROM information_schema.tables").fetchall()}

    def columns(self, name: str) -> list[str]:
        """Column names of a table or view in order (empty when it does not exist)."""
        return [r[0] for r in self.con.execute(
            "SELECT column_name FROM information_schema.columns WHERE table_name = ? ORDER BY ordinal_position",
            [name]).fetchall()]

    @contextmanager
    def registered(self, name: str, data) -> Iterator[duckdb.DuckDBPyConnection]:
        """A DataFrame or Arrow table visible to SQL as `name` for the block (bulk inserts, no row loops)."""
        self.con.register(name, data)
        try:
            yield self.con
        finally:
            self.con.unregister(name)

    def schema_version(self) -> int:
        """Highest applied migration version (0 for an empty file)."""
        if not self.has_relation("schema_migrations"):
            return 0
        return int(self.con.execute("SELECT coalesce(max(version), 0) FROM schema_migrations").fetchone()[0])

    def migrate(self) -> list[int]:
        """Apply pending migrations, each in its own transaction; returns the versions applied."""
        self.con.execute(
            "CREATE TABLE IF NOT EXISTS schema_migrations ("
            " version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TIMESTAMPTZ DEFAULT now())"
        )
        done = {row[0] for row in self.con.execute("SELECT version FROM schema_migrations").fetchall()}
        applied = []
        for mig in migrations():
            if mig.version in done:
                continue
            with self.transaction() as con:
                con.execute(mig.sql)
                con.execute("INSERT INTO schema_migrations (version, name) VALUES (?, ?)", [mig.version, mig.name])
            applied.append(mig.version)
        return applied

    def query_df(self, sql: str, params: list | None = None):
        """Run a read query and return a pandas DataFrame."""
        return self.con.execute(sql, params or []).df()
