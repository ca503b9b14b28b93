"""The simulator's commands end to end: sweep (CSV contract + predictions table), trajectory, predict."""

from __future__ import annotations

import duckdb
import pandas as pd

from tests.conftest import PROTOCOL_PATH, run_cli


def test_sweep_trajectory_and_predict_through_the_cli(tmp_path):
    grid = tmp_path / "grid.csv"
    grid.write_text("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s,kg_scale,dt_s\n"
                    "0.038,835.36,,1,1e-5\n0.038,835.36,517.67,1,1e-5\n0.051,1091.36,0,0.5,1e-5\n")
    wh = str(tmp_path / "w.duckdb")
    res = run_cli("sweep", str(grid), "--out", str(tmp_path / "r.csv"), "--warehouse", wh)
    assert res.returncode == 1 and f"no warehouse at {wh} (--warehouse)" in res.stderr  # sweep makes none
    res = run_cli("plan", str(PROTOCOL_PATH), "--days", "20", "--per-day", "12", "--out", str(tmp_path / "sheets"),
                  "--warehouse", wh)
    assert res.returncode == 0, res.stderr
    res = run_cli("sweep", str(grid), "--out", str(tmp_path / "r.csv"), "--warehouse", wh)
    assert res.returncode == 0, res.stderr
    out = pd.read_csv(tmp_path / "r.csv")
    assert list(out.columns[:5]) == ["foot_radius_m", "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s",
                                     "kg_scale", "dt_s"]
    assert list(out.columns[5:]) == ["joules", "heat_j", "mechanical_j", "ground_j", "apex_m", "max_depth_m",
                                     "stance_s", "status"]
    assert (out["status"] == "ok").all() and out["joules"].iloc[1] < out["joules"].iloc[0]

    res = run_cli("sweep", str(grid), "--trajectory", "2", "--out", str(tmp_path / "t.csv"))
    assert res.returncode == 0, res.stderr
    traj = pd.read_csv(tmp_path / "t.csv")
    assert {"stance", "flight"} <= set(traj["phase"]) and (traj["ground_power_w"] <= 0).all()

    res = run_cli("predict", str(PROTOCOL_PATH), "--warehouse", wh)
    assert res.returncode == 0, res.stderr
    assert "24 conditions, 24 ok" in res.stdout
    con = duckdb.connect(wh, read_only=True)
    n, modes, with_cond = con.execute(
        "SELECT count(*), count(DISTINCT mode), count(condition_id) FROM predictions").fetchone()
    con.close()
    assert n == 27 and modes == 1 and with_cond == 24

    bad = tmp_path / "bad.csv"
    bad.write_text("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,stiff,0\n")
    res = run_cli("sweep", str(bad), "--no-store")
    assert res.returncode == 1 and "bad.csv:2" in res.stderr and res.stderr.count("\n") == 1
