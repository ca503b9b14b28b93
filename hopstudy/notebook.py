"""The notebook entry: `hopstudy.open(path)` gives a read-only view of a study warehouse.

The contract views come back as pandas DataFrames, any analysis table by name, the report's own
figures as matplotlib Figures (drawn by the report's code from the same rows), and queries through
the locked-down read-only connection of `hopstudy sql`.

It never writes and never keeps the file open. DuckDB lets no other process open a file that one
process has open for writing, and a process that has it open, even read-only, keeps a writer out.
So every read opens the warehouse read-only, reads and closes it again: between reads `hopstudy
ingest`, `review` or `analyze` run as usual, and a read made while one of them is writing waits
a few seconds, then says the warehouse is busy.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from hopstudy.errors import HopstudyError, NoWarehouse, WarehouseBusy
from hopstudy.pipeline import open_warehouse
from hopstudy.store import notebook_sql, stats_sql
from hopstudy.store.db import Warehouse

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

T = TypeVar("T")
WAIT_S = 10.0
# `Study.sql` limits: a notebook holds far more rows than a terminal, still bounded.
SQL_ROW_LIMIT = 1_000_000
SQL_TIMEOUT_S = 120.0
SQL_MEMORY_LIMIT = "2GB"


def _contract_view(name: str, doc: str) -> property:
    """A contract view as a read-only attribute of `Study`, read afresh on each access."""

    def read(study: Study) -> pd.DataFrame:
        return study._contract(name)

    return property(read, doc=doc)


class Study:
    """A study warehouse, read-only. `experiments`, `jumps`, `conditions`, `predictions`, `raw_files` and
    `plan_slots` are the contract views as DataFrames (read afresh on each access); `table(name)` is an
    analysis table (`tables` lists them), `figure(name)` a figure of the report (`figure_names()`), and
    `sql(query)` runs queries only."""

    def __init__(self, path: str | Path, wait_s: float = WAIT_S):
        self.path = Path(path).expanduser()
        self.wait_s = wait_s
        if not self.path.is_file():
            raise NoWarehouse(f"{self.path}: no warehouse here (hopstudy.open reads a warehouse and never makes"
                              " one; `hopstudy demo` or `hopstudy plan` makes one)")
        with self._read() as wh:
            if not wh.has_relation("schema_migrations"):
                raise HopstudyError(f"{self.path}: a DuckDB file, but not a hopstudy warehouse (no schema)")

    def _busy(self, waited_s: float) -> WarehouseBusy:
        return WarehouseBusy(
            f"{self.path}: another process has the warehouse open for writing (DuckDB lets no other process"
            f" read it meanwhile); waited {waited_s:g} s, read again when it has finished")

    @contextmanager
    def _read(self) -> Iterator[Warehouse]:
        try:
            wh = open_warehouse(self.path, read_only=True, wait_s=self.wait_s)
        except WarehouseBusy:
            raise self._busy(self.wait_s) from None
        with wh:
            yield wh

    def _with(self, fn: Callable[[Warehouse], T]) -> T:
        with self._read() as wh:
            return fn(wh)

    # ------------------------------------------------------------ contract views

    def _contract(self, name: str) -> pd.DataFrame:
        def read(wh: Warehouse) -> pd.DataFrame:
            if not wh.has_relation(name):
                raise HopstudyError(f"{self.path}: no `{name}` in this warehouse (schema version"
                                    f" {wh.schema_version()}; open it once with this hopstudy to migrate it)")
            return notebook_sql.read_contract(wh, name)

        return self._with(read)

    experiments = _contract_view(
        "experiments", "One row per experiment run of the current inputs, with its energy and status.")
    jumps = _contract_view(
        "jumps", "One row per detected jump (`EXPERIMENT_ID/N`) with its events, apex and review decision.")
    conditions = _contract_view(
        "conditions", "One row per condition of every stored protocol version, in study order.")
    predictions = _contract_view("predictions", "One row per simulated condition or sweep point.")
    raw_files = _contract_view(
        "raw_files", "One row per ingested version of a raw file, with its line and damage counts.")
    plan_slots = _contract_view("plan_slots", "One row per planned experiment.")

    # ------------------------------------------------------------ analysis

    @property
    def tables(self) -> tuple[str, ...]:
        """Names of the analysis tables `table` reads."""
        return notebook_sql.ANALYSIS_TABLES

    def table(self, name: str) -> pd.DataFrame:
        """One analysis table (`hopstudy analyze` writes them) as stored by the newest analysis run."""
        if name not in notebook_sql.ANALYSIS_TABLES:
            raise HopstudyError(f"no analysis table {name!r}; the analysis tables are: "
                                + ", ".join(notebook_sql.ANALYSIS_TABLES))

        def read(wh: Warehouse) -> pd.DataFrame:
            if stats_sql.last_analysis_run(wh) is None:
                raise HopstudyError(f"{self.path}: not analysed yet, so {name} is empty (run `hopstudy analyze`)")
            return notebook_sql.read_analysis_table(wh, name)

        return self._with(read)

    @property
    def analysis_stale(self) -> bool | None:
        """True when the data changed after the newest analysis run, None when there has been none."""
        def read(wh: Warehouse) -> bool | None:
            return None if stats_sql.last_analysis_run(wh) is None else stats_sql.analysis_is_stale(wh)

        return self._with(read)

    # ------------------------------------------------------------ figures

    def _figures(self) -> dict[str, Figure]:
        """Every figure of the report, drawn by the report's own code from this warehouse."""
        from hopstudy.report import content, figures

        with self._read() as wh, figures.kept_figures() as kept:
            content.collect(wh, now=datetime.now(UTC))
        return kept

    def figure_names(self) -> tuple[str, ...]:
        """Names of the report's figures, as the report's HTML names them (`data-figure`)."""
        return tuple(self._figures())

    def figure(self, name: str) -> Figure:
        """One figure of the report as a matplotlib Figure, by its name ('fig4-energy') or the part before
        the first dash when that is unique ('fig4'). A figure whose data is missing says so in itself,
        as in the report."""
        drawn = self._figures()
        matches = [n for n in drawn if n == name] or [n for n in drawn if n.split("-", 1)[0] == name]
        if len(matches) != 1:
            raise HopstudyError(f"no report figure {name!r}; the figures are: {', '.join(drawn)}")
        return drawn[matches[0]]

    # ------------------------------------------------------------ queries

    def sql(self, query: str, limit: int = SQL_ROW_LIMIT, timeout_s: float = SQL_TIMEOUT_S,
            memory_limit: str = SQL_MEMORY_LIMIT) -> pd.DataFrame:
        """The last query's rows as a DataFrame. Queries only (SELECT, WITH, DESCRIBE, ...), on the
        locked-down read-only connection of `hopstudy sql`; anything else is refused. At most `limit` rows
        (a warning says when there were more)."""
        import pandas as pd

        from hopstudy.store.query import read_only_query

        try:
            res = read_only_query(self.path, query, row_limit=limit, timeout_s=timeout_s,
                                  memory_limit=memory_limit, wait_s=self.wait_s)
        except WarehouseBusy:
            raise self._busy(self.wait_s) from None
        if res.cut_at is not None:
            warnings.warn(f"sql: rows cut at {res.cut_at} (limit); the query has more", stacklevel=2)
        return pd.DataFrame.from_records(res.rows, columns=list(res.columns))

    def __repr__(self) -> str:
        def summary(wh: Warehouse) -> str:
            from hopstudy.store.report_sql import demo_counts

            n = demo_counts(wh)
            last = stats_sql.last_analysis_run(wh)
            state = ("not analysed" if last is None else
                     f"analysis {last['analysis_run_id']}" + (" (stale)" if stats_sql.analysis_is_stale(wh) else ""))
            return (f"{n['experiments']} experiments, {n['jumps']} jumps ({n['accepted']} accepted), "
                    f"{n['raw_files']} raw files; {state}")

        try:
            what = self._with(summary)
        except HopstudyError as exc:
            what = str(exc)
        return f"<hopstudy study {self.path}: {what}>"


__all__ = ["Study"]
