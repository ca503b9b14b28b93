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


def test_predict_calibrates_only_on_the_measurements_of_its_own_design(tmp_path):
    """Predicting another study's protocol in a warehouse holding the paper's measurements must not
    calibrate it on them (another medium) nor fail; a revised version of the paper's protocol (same
    design, another id) is calibrated on the paper's measured CE means, as the first prediction was."""
    import shutil

    from report_support import small_demo

    from tests.conftest import ROOT

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    wh = tmp_path / "wh.duckdb"
    shutil.copy(run.warehouse, wh)
    con = duckdb.connect(str(wh), read_only=True)
    before = dict(con.execute("SELECT extension_stiffness_n_per_m, any_value(calibration_offset_j) FROM predictions"
                              " WHERE starts_with(sweep_name, 'protocol:') GROUP BY 1").fetchall())
    con.close()
    assert len(before) == 2 and all(v is not None and abs(v) < 100 for v in before.values())

    res = run_cli("predict", str(ROOT / "protocols" / "sand-soft-springs.toml"), "--warehouse", str(wh))
    assert res.returncode == 0, res.stderr
    assert "no measured CE experiments of these conditions yet: raw predictions only" in res.stdout
    revised = tmp_path / "revised.toml"
    revised.write_text(PROTOCOL_PATH.read_text(encoding="utf-8").replace("height_margin_mm = 10.0",
                                                                         "height_margin_mm = 8.0"))
    res = run_cli("predict", str(revised), "--warehouse", str(wh))
    assert res.returncode == 0, res.stderr
    con = duckdb.connect(str(wh), read_only=True)
    sand = con.execute("SELECT count(*), count(calibrated_joules) FROM predictions"
                       " WHERE starts_with(sweep_name, 'protocol:sand-soft-springs@')").fetchone()
    again = dict(con.execute(
        "SELECT p.extension_stiffness_n_per_m, any_value(calibration_offset_j) FROM predictions p"
        " JOIN conditions c USING (condition_id) JOIN protocols r ON r.protocol_id = c.protocol_id"
        " WHERE r.source_path = ? GROUP BY 1", [str(revised)]).fetchall())
    con.close()
    assert sand == (9, 0)
    assert again.keys() == before.keys() and all(abs(again[k] - before[k]) < 1e-9 for k in before)


def test_a_grid_naming_a_column_twice_is_refused_in_one_line(tmp_path):
    """pandas would rename the second `foot_radius_m` to `foot_radius_m.1` and the sweep would run on the
    first without a word; spaces around a name do not make it another column."""
    for header in ("foot_radius_m,extension_stiffness_n_per_m,foot_radius_m",
                   "foot_radius_m,extension_stiffness_n_per_m, foot_radius_m"):
        grid = tmp_path / "twice.csv"
        grid.write_text(f"{header}\n0.038,835.36,0.051\n")
        out = tmp_path / "out.csv"
        res = run_cli("sweep", str(grid), "--out", str(out), "--no-store")
        assert res.returncode == 1 and not out.exists(), res.stdout + res.stderr
        assert res.stderr.strip() == f"error: {grid}:1: column(s) foot_radius_m named more than once in the header"
