"""hopstudy: plan, ingest, simulate and analyse legged-robot hopping energy studies on granular media."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the notebook entry loads pandas and DuckDB only when it is called
    from hopstudy.notebook import Study

__version__ = "0.1.0"


def open(path: str | os.PathLike[str]) -> Study:
    """A study warehouse opened read-only for a notebook: the contract views as DataFrames, the analysis
    tables, the report's figures and read-only SQL (see `hopstudy.notebook.Study`). Never writes; holds
    the file only while it reads.

        study = hopstudy.open("warehouse/demo-2025.duckdb")
        study.jumps, study.table("table4_savings"), study.figure("fig4-energy")
    """
    from hopstudy.notebook import Study

    return Study(path)
