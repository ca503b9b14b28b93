"""The notebook entry `hopstudy.open` on the real warehouse the small demo builds: the contract views and
every analysis table equal a direct read of the file, the report's figures come back as matplotlib
Figures, and the file is never written, never made, and never held between reads."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import duckdb
import pandas as pd
import pytest
from conftest import ROOT
from pandas.testing import assert_frame_equal
from report_support import small_demo

import hopstudy
from hopstudy.errors import HopstudyError, NoWarehouse, WarehouseBusy
from hopstudy.store.db import Warehouse

CONTRACT_ORDER = {"experiments": "experiment_id, run", "jumps": "experiment_id, jump_index",
                  "conditions": "protocol_id, study_order", "predictions": "run_id, point_index",
                  "raw_files": "ingested_at, path", "plan_slots": "plan_id, day, slot"}
REPORT_FIGURES = ("fig4-energy", "fig5-apex", "fig2-sweep", "fig8-trajectory", "fig1-ground-power",
                  "fig-passive-draw", "fig-predictions")
ANALYSIS_TABLES = ("table1_anova", "table2_pooled", "table3_pairwise", "table4_savings", "savings_by_ad",
                   "table5_foot_size", "pooled_by_stiffness", "heights_vs_ce", "several_starts",
                   "accepted_jump_counts", "predictions_vs_results", "whole_design_anova", "mixed_model",
                   "power_analysis", "analysis_runs")


@pytest.fixture(scope="module")
def demo_warehouse() -> Path:
    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    return run.warehouse


def _direct(path: Path, sql: str) -> pd.DataFrame:
    con = duckdb.connect(str(path), read_only=True)
    try:
        return con.execute(sql).df()
    finally:
        con.close()


def _fingerprint(path: Path) -> tuple[str, int, int, list[str]]:
    st = path.stat()
    return (hashlib.sha256(path.read_bytes()).hexdigest(), st.st_mtime_ns, st.st_size,
            sorted(p.name for p in path.parent.iterdir()))


def test_contract_views_are_the_files_rows(demo_warehouse):
    study = hopstudy.open(demo_warehouse)
    for name, order in CONTRACT_ORDER.items():
        got = getattr(study, name)
        assert isinstance(got, pd.DataFrame) and len(got) > 0, name
        assert_frame_equal(got, _direct(demo_warehouse, f"SELECT * FROM {name} ORDER BY {order}"), obj=name)
    jumps = study.jumps
    assert {"jump_id", "experiment_id", "apex_m", "decision"} <= set(jumps.columns)
    assert set(study.experiments["condition_id"]) <= set(study.conditions["condition_id"])


def test_every_analysis_table_is_readable_and_equals_the_stored_rows(demo_warehouse):
    study = hopstudy.open(demo_warehouse)
    assert study.tables == ANALYSIS_TABLES
    counts = _direct(demo_warehouse, "SELECT tables_json FROM analysis_runs ORDER BY created_at DESC LIMIT 1")
    rows = json.loads(counts["tables_json"].iloc[0])["rows"]
    for name in ANALYSIS_TABLES:
        got = study.table(name)
        assert len(got) > 0, name
        if name != "analysis_runs":
            assert len(got) == rows[name], name
            assert_frame_equal(got, _direct(demo_warehouse, f"SELECT * FROM {name} ORDER BY rowid"), obj=name)
    heights = study.table("heights_vs_ce")
    assert {"margin_mm", "noninferiority_p_value", "noninferior", "equivalence_p_value"} <= set(heights.columns)
    assert (heights["margin_mm"] == 10.0).all()
    assert study.analysis_stale is False
    with pytest.raises(HopstudyError) as exc:
        study.table("table6")
    assert "no analysis table 'table6'" in str(exc.value)
    assert all(name in str(exc.value) for name in ANALYSIS_TABLES)


def test_figures_are_the_reports_as_matplotlib_figures(demo_warehouse):
    from matplotlib.figure import Figure

    study = hopstudy.open(demo_warehouse)
    assert study.figure_names() == REPORT_FIGURES
    fig = study.figure("fig4-energy")
    assert isinstance(fig, Figure) and fig.axes
    assert "joules per jump" in fig.axes[0].get_ylabel()
    assert len(fig.axes[0].lines) > 0  # drawn from the measured means, not the empty placeholder
    assert fig._repr_png_().startswith(b"\x89PNG\r\n\x1a\n")  # what Jupyter shows without a pyplot backend
    short = study.figure("fig5")
    assert isinstance(short, Figure) and "apex height" in short.axes[0].get_ylabel()
    with pytest.raises(HopstudyError) as exc:
        study.figure("fig")  # the part before the dash of two figures: ambiguous
    assert all(name in str(exc.value) for name in REPORT_FIGURES)


def test_sql_runs_queries_and_refuses_writes(demo_warehouse):
    study = hopstudy.open(demo_warehouse)
    got = study.sql("SELECT decision, count(*) AS n FROM jumps GROUP BY 1 ORDER BY 1")
    assert_frame_equal(got, _direct(demo_warehouse, "SELECT decision, count(*) AS n FROM jumps GROUP BY 1 ORDER BY 1"),
                       check_dtype=False)
    before = len(study.jumps)
    for statement in ("DELETE FROM review_decisions", "INSERT INTO plan_days VALUES ('p', 1, '2025-01-01')",
                      "DROP TABLE table1_anova", "CREATE TABLE x AS SELECT 1", "COPY jumps TO 'out.csv'",
                      "ATTACH 'other.duckdb'", "SET threads = 1", "UPDATE conditions SET code = 'x'"):
        with pytest.raises(HopstudyError, match="refused"):
            study.sql(statement)
    assert len(study.jumps) == before
    with pytest.warns(UserWarning, match="rows cut at 5"):
        assert len(study.sql("SELECT * FROM jumps", limit=5)) == 5


def test_using_every_part_leaves_the_file_as_it_was(demo_warehouse):
    before = _fingerprint(demo_warehouse)
    study = hopstudy.open(demo_warehouse)
    for name in CONTRACT_ORDER:
        getattr(study, name)
    for name in study.tables:
        study.table(name)
    study.figure_names()
    study.sql("SELECT count(*) FROM experiments")
    assert "experiments" in repr(study) and "analysis" in repr(study)
    assert _fingerprint(demo_warehouse) == before


def test_a_missing_path_is_refused_and_not_made(tmp_path):
    missing = tmp_path / "nowhere" / "study.duckdb"
    with pytest.raises(NoWarehouse, match="no warehouse here"):
        hopstudy.open(missing)
    assert not missing.parent.exists()
    with pytest.raises(NoWarehouse):
        hopstudy.open(tmp_path)  # a folder is not a warehouse either
    not_duckdb = tmp_path / "notes.duckdb"
    not_duckdb.write_text("field notes, not a database\n")
    with pytest.raises(HopstudyError, match="cannot open warehouse"):
        hopstudy.open(not_duckdb)
    assert not_duckdb.read_text() == "field notes, not a database\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.duckdb"]


def test_a_warehouse_never_analysed_says_so(tmp_path):
    path = tmp_path / "fresh.duckdb"
    Warehouse.open(path).close()
    study = hopstudy.open(path)
    assert study.experiments.empty and study.analysis_stale is None
    with pytest.raises(HopstudyError, match=r"not analysed yet, so table4_savings is empty \(run `hopstudy analyze`\)"):
        study.table("table4_savings")
    bare = tmp_path / "bare.duckdb"
    duckdb.connect(str(bare)).close()
    with pytest.raises(HopstudyError, match="not a hopstudy warehouse"):
        hopstudy.open(bare)


def _holder(path: Path, read_only: bool) -> subprocess.Popen:
    """Another process that keeps the warehouse open (for writing, or read-only) until told to stop."""
    code = ("import sys, duckdb; c = duckdb.connect(sys.argv[1], read_only=sys.argv[2] == 'ro');"
            " print('open', flush=True); sys.stdin.readline()")
    proc = subprocess.Popen([sys.executable, "-c", code, str(path), "ro" if read_only else "rw"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert proc.stdout.readline().strip() == "open"
    return proc


def test_reads_open_read_only_hold_nothing_between_them_and_wait_for_a_writer(demo_warehouse, tmp_path):
    path = tmp_path / "copy.duckdb"
    shutil.copy(demo_warehouse, path)
    study = hopstudy.open(path)
    study.wait_s = 0.5
    n = len(study.experiments)
    with Warehouse.open(path, wait_s=0.0) as wh:  # a writer gets in at once while the study is open
        assert not wh.read_only
    reader = _holder(path, read_only=True)  # DuckDB lets readers share the file and keeps writers out
    try:
        assert len(study.experiments) == n and len(study.table("heights_vs_ce")) == 20
        assert len(study.sql("SELECT * FROM jumps")) == len(study.jumps)
    finally:
        reader.communicate("\n", timeout=30)
    writer = _holder(path, read_only=False)
    try:
        started = time.monotonic()
        with pytest.raises(WarehouseBusy, match="another process has the warehouse open for writing"):
            _ = study.jumps
        assert time.monotonic() - started >= 0.5
        with pytest.raises(WarehouseBusy, match="waited 0.5 s"):
            study.sql("SELECT 1")
    finally:
        writer.communicate("\n", timeout=30)
    assert len(study.experiments) == n
