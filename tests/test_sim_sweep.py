"""Sweeps: the grid CSV contract, validation errors, Dask, protocol predictions in the warehouse,
calibration."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hopstudy.errors import HopstudyError
from hopstudy.predict import predict_protocol, store_results, sweep_file
from hopstudy.sim import sweep
from hopstudy.sim.model import SimPoint, simulate_jump
from hopstudy.sim.sweep import (
    RESULT_COLUMNS,
    apply_calibration,
    calibration_offsets,
    figure2_grid,
    read_grid,
    run_sweep,
)
from hopstudy.store import sim_sql
from hopstudy.store.db import Warehouse

FAST = 1e-5  # time step for tests; the model is the same at 1e-6


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "grid.csv"
    path.write_text(text)
    return path


def test_results_repeat_grid_columns_in_order_and_add_contract_columns(tmp_path):
    path = write(tmp_path, "label,ad_coefficient_kg_per_s,extension_stiffness_n_per_m,foot_radius_m,dt_s\n"
                           f"ce,,835.36,0.038,{FAST}\nzero,0,835.36,0.038,{FAST}\nad,517.67,1091.36,0.051,{FAST}\n")
    grid = read_grid(path)
    out = run_sweep(grid, progress=False)
    assert list(out.columns) == list(grid.columns) + list(RESULT_COLUMNS)
    assert list(out["label"]) == ["ce", "zero", "ad"]
    assert (out["status"] == "ok").all()
    assert out.loc[0, "joules"] == out.loc[1, "joules"]  # empty and 0 are both CE
    want = simulate_jump(SimPoint(0.051, 1091.36, 517.67, dt_s=FAST))
    assert out.loc[2, "joules"] == want.joules and out.loc[2, "apex_m"] == want.apex_m
    assert out.loc[2, "ground_j"] == pytest.approx(want.ground_j, rel=1e-15)


def test_optional_columns_change_the_point(tmp_path):
    path = write(tmp_path, "foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s,kg_scale,bg_scale,"
                           f"v0_m_per_s,dt_s\n0.038,835.36,0,2,0.5,-0.8,{FAST}\n0.038,835.36,0,,,,{FAST}\n")
    out = run_sweep(read_grid(path), progress=False)
    scaled = simulate_jump(SimPoint(0.038, 835.36, 0, 2.0, 0.5, -0.8, FAST))
    default = simulate_jump(SimPoint(0.038, 835.36, dt_s=FAST))
    assert out["joules"].tolist() == [scaled.joules, default.joules]
    assert scaled.joules != default.joules


@pytest.mark.parametrize(("text", "message"), [
    ("foot_radius_m,ad_coefficient_kg_per_s\n0.038,0\n", r"grid\.csv:1: missing column\(s\) extension_stiffness"),
    ("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835,0\n0.05,stiff,0\n",
     r"grid\.csv:3: column extension_stiffness_n_per_m: 'stiff' is not a number"),
    ("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n,835,0\n",
     r"grid\.csv:2: column foot_radius_m: empty"),
    ("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s,dt_s\n0.038,835,0,0.01\n",
     r"grid\.csv:2: column dt_s: 0\.01 is outside"),
    ("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n38,835,0\n",
     r"grid\.csv:2: column foot_radius_m: 38\.0 is outside"),
    ("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n", r"no points"),
    # numbers Python's float() takes but a CSV reader (pandas, a spreadsheet) does not: refused, never a
    # value the results file would show empty while the jump ran on another
    ("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835,1_86\n",
     r"grid\.csv:2: column ad_coefficient_kg_per_s: '1_86' is not a plain decimal number"),
    ("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s,kg_scale\n0.038,835,186,1\n0.038,835,186,\u0661\n",
     r"grid\.csv:3: column kg_scale: '\u0661' is not a plain decimal number"),
])
def test_bad_grids_name_file_line_and_column(tmp_path, text, message):
    with pytest.raises(HopstudyError, match=message):
        read_grid(write(tmp_path, text))


def test_missing_grid_file_is_a_clear_error(tmp_path):
    with pytest.raises(HopstudyError, match="no such grid file"):
        read_grid(tmp_path / "nope.csv")


def test_dataframe_grid_is_validated_too():
    grid = pd.DataFrame({"foot_radius_m": [0.038], "extension_stiffness_n_per_m": ["x"],
                         "ad_coefficient_kg_per_s": [0]})
    with pytest.raises(HopstudyError, match="grid:2: column extension_stiffness_n_per_m"):
        run_sweep(grid, progress=False)


def test_failed_points_are_flagged_not_nan_silently():
    grid = pd.DataFrame({"foot_radius_m": [0.038, 0.038], "extension_stiffness_n_per_m": [835.36, 835.36],
                         "ad_coefficient_kg_per_s": [0, 0], "v0_m_per_s": [-1.5, -1.0], "dt_s": [FAST, FAST]})
    out = run_sweep(grid, mode="published", progress=False)
    assert out["status"].tolist() == ["singular_leg", "ok"]
    assert math.isnan(out.loc[0, "joules"]) and out.loc[1, "joules"] > 0


def test_figure2_grid_is_500_points_over_the_papers_factors():
    grid = figure2_grid()
    assert len(grid) == 500 and not grid.duplicated().any()
    assert sorted(grid["foot_radius_m"].unique()) == [0.038, 0.051]
    assert sorted(grid["extension_stiffness_n_per_m"].unique()) == [835.36, 1091.36]
    assert grid["ad_coefficient_kg_per_s"].min() == 0 and grid["ad_coefficient_kg_per_s"].max() >= 900
    assert {(1.0, 1.0), (0.5, 2.0), (2.0, 0.5)} <= set(zip(grid["kg_scale"], grid["bg_scale"], strict=True))


def test_sweep_on_a_dask_cluster_matches_the_local_sweep():
    from dask.distributed import LocalCluster

    grid = figure2_grid().iloc[::50].reset_index(drop=True).assign(dt_s=FAST)
    local = run_sweep(grid, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = run_sweep(grid, dask_address=cluster.scheduler_address, progress=False)
    pd.testing.assert_frame_equal(local, remote)


def test_unreachable_dask_scheduler_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(sweep, "DASK_CONNECT_TIMEOUT_S", 1.0)
    grid = pd.DataFrame({"foot_radius_m": [0.038], "extension_stiffness_n_per_m": [835.36],
                         "ad_coefficient_kg_per_s": [0], "dt_s": [FAST]})
    with pytest.raises(HopstudyError, match="dask scheduler tcp://127.0.0.1:9: cannot connect"):
        run_sweep(grid, dask_address="tcp://127.0.0.1:9", progress=False)


@dataclass(frozen=True)
class Cond:
    condition_id: str
    foot_radius_m: float
    extension_stiffness_n_per_m: float
    controller: str
    ad_coefficient_kg_per_s: float | None


def test_predict_protocol_stores_conditions(tmp_path):
    conditions = [Cond("ce-s", 0.038, 835.36, "CE", None), Cond("ad-s", 0.038, 835.36, "AD", 517.67),
                  Cond("ce-l", 0.051, 835.36, "CE", None)]
    with Warehouse.open(tmp_path / "wh.duckdb") as wh:
        pred = predict_protocol(wh, conditions)
        stored = sim_sql.load_predictions(wh, run_id=pred["run_id"].iloc[0])
    assert pred["condition_id"].tolist() == ["ce-s", "ad-s", "ce-l"]
    assert (pred["status"] == "ok").all() and pred.loc[1, "joules"] < pred.loc[0, "joules"]
    assert stored["condition_id"].tolist() == ["ce-s", "ad-s", "ce-l"]
    assert stored["controller"].tolist() == ["CE", "AD", "CE"]
    assert stored["ad_coefficient_kg_per_s"].isna().tolist() == [True, False, True]
    assert stored["joules"].tolist() == pred["joules"].tolist()
    assert (stored["mode"] == "paper").all() and (stored["dt_s"] == 1e-6).all()
    assert stored["simulator_version"].str.contains("sim", regex=False, na=False).all()


def test_predict_protocol_runs_the_papers_24_conditions(protocol, tmp_path):
    with Warehouse.open(tmp_path / "wh.duckdb") as wh:
        pred = predict_protocol(wh, protocol)
        n = wh.con.execute("SELECT count(*) FROM predictions WHERE status = 'ok'").fetchone()[0]
    assert len(pred) == 24 and n == 24
    ce = pred[pred["ad_coefficient_kg_per_s"].isna()]
    assert len(ce) == 4


def test_sweep_file_writes_csv_and_warehouse_and_calibration_round_trips(tmp_path):
    path = write(tmp_path, "foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s,dt_s\n"
                           f"0.038,835.36,0,{FAST}\n0.051,835.36,0,{FAST}\n0.038,835.36,517.67,{FAST}\n"
                           f"0.038,1091.36,0,{FAST}\n0.038,835.36,0,{FAST * 2}\n")
    with Warehouse.open(tmp_path / "wh.duckdb") as wh:
        run = sweep_file(wh, path, tmp_path / "out" / "results.csv", mode="published")
        written = pd.read_csv(run.out_path)
        assert list(written.columns) == ["foot_radius_m", "extension_stiffness_n_per_m",
                                         "ad_coefficient_kg_per_s", "dt_s", *RESULT_COLUMNS]
        assert run.n_points == 5 and run.n_ok == 5 and run.stored
        stored = sim_sql.load_predictions(wh, sweep_name="grid", mode="published", latest=True)
        assert stored["run_id"].unique().tolist() == [run.run_id]
        np.testing.assert_allclose(stored["joules"], written["joules"], rtol=1e-15)

        offsets = calibration_offsets(run.results, {835.36: 60.0, 1091.36: 70.0})
        ce_835 = run.results.iloc[[0, 1, 4]]
        # mean over feet: average the small foot's two CE points first, then the two feet
        small = ce_835[ce_835["foot_radius_m"] == 0.038]["joules"].mean()
        large = ce_835[ce_835["foot_radius_m"] == 0.051]["joules"].mean()
        assert offsets[835.36] == pytest.approx(60.0 - (small + large) / 2, rel=1e-12)
        assert offsets[1091.36] == pytest.approx(70.0 - run.results.loc[3, "joules"], rel=1e-12)
        shifted = apply_calibration(run.results, offsets)
        assert shifted.loc[3, "calibrated_joules"] == pytest.approx(70.0)
        assert sim_sql.save_calibration(wh, run.run_id, offsets) == 5
        again = sim_sql.load_predictions(wh, run_id=run.run_id)
        np.testing.assert_allclose(again["calibrated_joules"], shifted["calibrated_joules"], rtol=1e-12)
        with pytest.raises(HopstudyError, match="already stored"):
            store_results(wh, run.results, run.run_id, "grid", "published")
    with pytest.raises(HopstudyError, match="no simulated CE jump at extension stiffness 999"):
        calibration_offsets(run.results, {999.0: 1.0})


def test_named_grid_and_bad_mode(tmp_path):
    with pytest.raises(HopstudyError, match="mode 'fast'"):
        run_sweep(figure2_grid().head(1), mode="fast", progress=False)
    with pytest.raises(HopstudyError, match="no such grid file"):
        sweep_file(None, tmp_path / "figure3.csv")


def test_figure2_summary_finds_saving_elbow_and_low_jumps():
    from hopstudy.sim.sweep import figure2_summary

    results = pd.DataFrame({
        "foot_radius_m": 0.038, "extension_stiffness_n_per_m": 835.36,
        "ad_coefficient_kg_per_s": [np.nan, 100, 200, 300, 400],
        "joules": [40.0, 34.0, 31.0, 30.0, 10.0], "apex_m": [0.40, 0.40, 0.39, 0.39, 0.25],
        "status": ["ok"] * 5,
    })
    row = figure2_summary(results).iloc[0]
    assert row["ce_joules"] == 40.0 and row["min_joules"] == 30.0 and row["ad_at_min_kg_per_s"] == 300
    assert row["saving_pct"] == pytest.approx(25.0)
    assert row["elbow_ad_kg_per_s"] == 200  # 9 of the 10 J saved
    assert row["apex_drop_ad_kg_per_s"] == 400  # the cheap 400 kg/s jump is 15 cm lower: left out


def test_predict_study_stores_the_example_jumps_the_report_draws(protocol, tmp_path):
    """`predict` stores the CE and AD example jumps (smallest foot, softest spring, middle AD coefficient)
    and the ground-power grid with its run, so the report reads them instead of simulating."""
    from hopstudy.predict import TRAJECTORY_EVERY_S, example_points, predict_study
    from hopstudy.sim.model import SimPoint, ground_power_grid, trajectory
    from hopstudy.store import report_sql

    ce_point, ad_point = example_points(protocol)
    assert (ce_point, ad_point) == (SimPoint(0.038, 835.36, 0.0), SimPoint(0.038, 835.36, 517.67))
    with Warehouse.open(tmp_path / "wh.duckdb") as wh:
        run = predict_study(wh, protocol, progress=False)
        assert run.calibration_offsets_j == {}
        jumps, samples, grid = report_sql.example_jumps(wh, wh.relations(), run.run_id)
    expected = trajectory(ad_point, every_s=TRAJECTORY_EVERY_S)
    stored = samples[samples["controller"] == "AD"].drop(columns=["run_id", "controller", "sample_index"])
    pd.testing.assert_frame_equal(stored.reset_index(drop=True), expected, check_dtype=False)
    ad = jumps.set_index("controller").loc["AD"]
    assert ad["joules"] == expected.attrs["jump"]["joules"] and ad["ad_coefficient_kg_per_s"] == 517.67
    pred = run.predictions.set_index("condition_id")
    same = pred[(pred["foot_radius_m"] == 0.038) & (pred["extension_stiffness_n_per_m"] == 835.36)
                & (pred["ad_coefficient_kg_per_s"] == 517.67)]
    assert same["joules"].iloc[0] == ad["joules"]  # the example jump is the prediction of that condition
    assert len(grid) == 90 * 90 and set(grid["depth_index"]) == set(range(90))
    depth = max(0.01, 1.1 * -samples.loc[samples["phase"] == "stance", "x_f_m"].min())
    speed = max(0.2, 1.05 * -samples.loc[samples["phase"] == "stance", "v_f_m_per_s"].min())
    x_f, v_f, power = ground_power_grid(0.038, depth, speed)
    np.testing.assert_array_equal(grid["power_w"].to_numpy().reshape(90, 90), power)
    np.testing.assert_array_equal(grid.drop_duplicates("depth_index")["x_f_m"], x_f)
    np.testing.assert_array_equal(grid.drop_duplicates("velocity_index").sort_values("velocity_index")["v_f_m_per_s"],
                                  v_f)
