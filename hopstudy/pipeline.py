"""The study pipeline: the one place (with the CLI, which calls it) that opens the warehouse.

Every stage function takes an open `Warehouse` and typed values and never opens one itself; the
commands and the demo open it here and call the same stage functions in the same order:

    plan       hopstudy.plan.plan_study
    ingest     hopstudy.ingest_stage.ingest_paths
    jumps      hopstudy.jumps.segment_all
    review     hopstudy.review.decisions (accept_unflagged, accept, reject)
    predict    hopstudy.predict.predict_study, then hopstudy.predict.sweep_file for a sweep
    analyze    hopstudy.analysis.analyze
    report     hopstudy.report.build_report

This module imports only the store, so opening a warehouse costs Python + DuckDB and no more.
"""

from __future__ import annotations

from pathlib import Path

from hopstudy.store.db import Warehouse

STAGES = ("plan", "ingest", "jumps", "review", "predict", "analyze", "report")


def open_warehouse(path: str | Path | None = None, read_only: bool = False, wait_s: float = 3.0) -> Warehouse:
    """Open the warehouse at `path` (default: $HOPSTUDY_WAREHOUSE or warehouse/hopstudy.duckdb) for a
    stage: creating and migrating it when writing; read-only opens never change the file."""
    return Warehouse.open(path, read_only=read_only, wait_s=wait_s)


__all__ = ["STAGES", "open_warehouse"]
