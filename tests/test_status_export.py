"""`hopstudy status` counts and the Parquet export/import round trip on a real ingested study."""

from __future__ import annotations

import json

import pytest

from hopstudy.ingest import ingest_paths
from hopstudy.jumps import segment_all
from hopstudy.plan import make_plan, store_plan
from hopstudy.review import decisions
from hopstudy.store import Warehouse
from hopstudy.store.transfer import export_warehouse, import_warehouse, table_fingerprints
from hopstudy.synth.study import write_study
from tests.conftest import run_cli


@pytest.fixture(scope="module")
def study_wh(tmp_path_factory):
    from hopstudy.protocol import load_protocol
    from tests.conftest import PROTOCOL_PATH

    protocol = load_protocol(PROTOCOL_PATH)
    root = tmp_path_factory.mktemp("study")
    plan = make_plan(protocol, 6, 40, "auto", 3)
    truth = write_study(root / "raw", plan, protocol, seed=4, pot_duration_s=20, pot_jumps=2, pot_every=60)
    path = root / "w.duckdb"
    with Warehouse.open(path) as wh:
        store_plan(wh, protocol, plan)
        ingest_paths(wh, [root / "raw" / "sheet.csv", root / "raw" / "passive.csv"], protocol=protocol)
        segment_all(wh, protocol)
        queue = decisions.review_queue(wh)
        decisions.reject(wh, queue["jump_id"].iloc[0], "tester", "hand in the way")
    return path, plan, truth


def test_status_counts_what_is_planned_run_damaged_and_pending(study_wh):
    path, plan, _ = study_wh
    res = run_cli("status", "--format", "json", "--warehouse", str(path))
    assert res.returncode == 0, res.stderr
    st = json.loads(res.stdout)
    with Warehouse.open(path, read_only=True) as wh:
        n_exp = wh.con.execute("SELECT count(*) FROM experiments WHERE status <> 'stale'").fetchone()[0]
        n_jumps = wh.con.execute("SELECT count(*) FROM jumps").fetchone()[0]
        damaged = wh.con.execute("SELECT sum(lines_damaged) FROM raw_files WHERE status = 'current'").fetchone()[0]
        n_pot = wh.con.execute("SELECT count(*) FROM pot_logs").fetchone()[0]
    assert st["plan"]["planned_experiments"] == len(plan.slots) == 240
    assert st["experiments"]["run"] == n_exp
    assert st["raw_files"]["pot_logs"] == n_pot > 0
    assert st["raw_files"]["lines_damaged"] == damaged and st["raw_files"]["charger_records"] > 0
    assert st["jumps"]["detected"] == n_jumps
    assert st["jumps"]["rejected"] == 1 and st["jumps"]["pending_review"] == n_jumps - 1
    assert st["analysis_stale"] is True
    text = run_cli("status", "--warehouse", str(path)).stdout
    assert f"{n_jumps - 1} pending review" in text and "analysis: stale" in text


def test_export_import_round_trip_is_exact(study_wh, tmp_path):
    path, _, _ = study_wh
    with Warehouse.open(path, read_only=True) as wh:
        before = table_fingerprints(wh)
        export_warehouse(wh, tmp_path / "export")
        jumps_before = wh.con.execute("SELECT * FROM jumps ORDER BY jump_id").df()
    manifest = json.loads((tmp_path / "export" / "hopstudy-export.json").read_text())
    assert manifest["tables"]["pot_sample_rows"] > 0 and (tmp_path / "export" / "experiments_raw.parquet").exists()
    import duckdb

    view = duckdb.connect().execute(
        f"SELECT count(*), count(joules_per_jump) FROM read_parquet('{tmp_path / 'export' / 'views' / 'experiments.parquet'}')"
    ).fetchone()
    assert view[0] == manifest["views"]["experiments"] and view[1] > 0 and "jumps" in manifest["views"]
    res = run_cli("import", str(tmp_path / "export"), "--warehouse", str(tmp_path / "copy.duckdb"))
    assert res.returncode == 0, res.stderr
    with Warehouse.open(tmp_path / "copy.duckdb", read_only=True) as wh:
        assert table_fingerprints(wh) == before
        jumps_after = wh.con.execute("SELECT * FROM jumps ORDER BY jump_id").df()
    assert jumps_after.equals(jumps_before)
    again = run_cli("import", str(tmp_path / "export"), "--warehouse", str(tmp_path / "copy.duckdb"))
    assert again.returncode == 1 and "not empty" in again.stderr
    with Warehouse.open(tmp_path / "empty.duckdb") as wh, pytest.raises(Exception, match="not a hopstudy export"):
        import_warehouse(wh, tmp_path)
