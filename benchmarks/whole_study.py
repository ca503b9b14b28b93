"""A whole study for the stage benchmarks (the demo's 300 experiments, or a given warehouse), the DuckDB
floor they are measured beside, and the machine's load while they ran."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path


def whole_study_copy(tmp: Path, warehouse: Path | None) -> Path:
    """A private copy of `warehouse`, or of a fresh full demo study made under `tmp` (a few minutes)."""
    if warehouse is None:
        from hopstudy.demo import run_demo

        print("making a whole study with the demo (300 experiments) ...", flush=True)
        warehouse = run_demo(tmp / "demo", size="full", progress=False, formats=("html",)).warehouse
    path = tmp / "bench.duckdb"
    shutil.copy(warehouse, path)
    return path


def current_pot_paths(warehouse: Path) -> list[str]:
    """The raw files of the current pot logs a warehouse ingested (absolute paths, as stored)."""
    import duckdb

    con = duckdb.connect(str(warehouse), read_only=True)
    try:
        return [r[0] for r in con.execute(
            "SELECT path FROM raw_files WHERE kind = 'pot' AND status = 'current' ORDER BY path").fetchall()]
    finally:
        con.close()


def duckdb_csv_floor(paths: list[str]) -> tuple[float, int]:
    """DuckDB's own CSV reader loading these pot logs into a table of a fresh warehouse file:
    (seconds, rows). The floor the issue measures the ingest and the stages against."""
    import duckdb

    with tempfile.TemporaryDirectory(prefix="csv-floor-") as tmp:
        con = duckdb.connect(str(Path(tmp) / "floor.duckdb"))
        try:
            con.execute("SET enable_progress_bar = false")
            t0 = time.perf_counter()
            con.execute(
                "CREATE TABLE pot_csv AS SELECT * FROM read_csv($files, comment = '#', header = true,"
                " columns = {'seq': 'BIGINT', 't_ms': 'BIGINT', 'counts': 'BIGINT', 'mode': 'SMALLINT'},"
                " ignore_errors = true)", {"files": paths})
            seconds = time.perf_counter() - t0
            rows = con.execute("SELECT count(*) FROM pot_csv").fetchall()[0][0]
        finally:
            con.close()
    return seconds, int(rows)


def load_average() -> str:
    """The 1, 5 and 15 minute load averages and the core count, for the record beside a timing."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} on {os.cpu_count()} cores"
