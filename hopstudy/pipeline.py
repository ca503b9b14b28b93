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

This module imports only the store (and the error types), so opening a warehouse costs Python + DuckDB
and no more. It also finds the warehouse: see `locate_warehouse`.
"""

from __future__ import annotations

import os
from pathlib import Path

from hopstudy.errors import NoWarehouse
from hopstudy.store.db import DEFAULT_PATH, Warehouse, default_warehouse_path

STAGES = ("plan", "ingest", "jumps", "review", "predict", "analyze", "report")
RAW_FOLDER = "raw"
POINT_ELSEWHERE = "point at another with --warehouse PATH or HOPSTUDY_WAREHOUSE=PATH"


def locate_warehouse(path: str | Path | None = None, create: bool = False) -> Path:
    """The warehouse file a command works on: `path` (--warehouse), else $HOPSTUDY_WAREHOUSE, else the
    nearest warehouse/hopstudy.duckdb in the working directory or its parents.

    Only a command that makes a study (`plan`; `demo` and `import` build their own) passes `create`;
    for any other a missing warehouse is refused naming the path looked for, never made by accident. A
    warehouse is never made inside a raw folder (a folder named `raw` above it)."""
    if path is not None and str(path) == ":memory:":
        return Path(":memory:")
    target = Path(path) if path is not None else default_warehouse_path()
    if target.exists() or target.is_symlink():
        return target
    if not create:
        if path is not None:
            where = f"{target} (--warehouse)"
        elif os.environ.get("HOPSTUDY_WAREHOUSE"):
            where = f"{target} (HOPSTUDY_WAREHOUSE)"
        else:
            where = f"{Path.cwd() / DEFAULT_PATH} (nor in any folder above)"
        raise NoWarehouse(f"no warehouse at {where}: make one with `hopstudy plan PROTOCOL ...` in the study"
                          f" folder, or {POINT_ELSEWHERE}")
    check_not_in_raw(target)
    return target


def check_not_in_raw(target: str | Path) -> None:
    """Refuse a new warehouse inside a raw folder (raw/ holds the lab's immutable logs only)."""
    absolute = Path(os.path.abspath(target))
    for folder in absolute.parents:
        if folder.name == RAW_FOLDER:
            raise NoWarehouse(f"{target}: would make a warehouse inside the raw folder {folder}; run from the"
                              f" study folder (the one holding {RAW_FOLDER}/), or {POINT_ELSEWHERE}")


def open_warehouse(path: str | Path | None = None, read_only: bool = False, wait_s: float = 3.0,
                   create: bool = False) -> Warehouse:
    """Open the warehouse `locate_warehouse` finds for a stage, migrating it when writing; read-only opens
    never change the file. A missing one is made only with `create` (see `locate_warehouse`)."""
    target = locate_warehouse(path, create=create and not read_only)
    return Warehouse.open(target, read_only=read_only, wait_s=wait_s)


__all__ = ["STAGES", "check_not_in_raw", "locate_warehouse", "open_warehouse"]
