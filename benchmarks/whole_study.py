"""A whole study for the analyze and report benchmarks: the demo's 300 experiments, or a given warehouse."""

from __future__ import annotations

import shutil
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
