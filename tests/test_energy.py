"""Passive-draw fit and joules per jump against independent references and hand-worked values."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import statsmodels.api as sm
from test_ingest_stage import row, small_plan, write_sheet

from hopstudy.energy import fit_passive
from hopstudy.errors import HopstudyError

X = np.array([20, 24, 30, 40, 50, 60], dtype=float)
Y = np.array([130.9, 152.4, 186.0, 240.3, 296.7, 351.2])


def test_fit_matches_statsmodels_ols_with_prediction_interval():
    fit = fit_passive(X, Y, at_duration_min=12.0)
    ols = sm.OLS(Y, sm.add_constant(X)).fit()
    assert fit.a_mah == pytest.approx(ols.params[0], rel=1e-12)
    assert fit.b_mah_per_min == pytest.approx(ols.params[1], rel=1e-12)
    assert fit.r_squared == pytest.approx(ols.rsquared, rel=1e-12)
    assert (fit.se_a, fit.se_b) == pytest.approx(tuple(ols.bse), rel=1e-10)
    pred = ols.get_prediction(np.array([[1.0, 12.0]])).summary_frame(alpha=0.05)
    assert fit.predicted_mah == pytest.approx(pred["mean"].iloc[0], rel=1e-12)
    assert (fit.pi_low, fit.pi_high) == pytest.approx((pred["obs_ci_lower"].iloc[0], pred["obs_ci_upper"].iloc[0]),
                                                      rel=1e-10)
    assert fit.at(12.5) == pytest.approx(ols.params[0] + 12.5 * ols.params[1])


def test_paper_like_points_give_about_86_mah_at_12_min():
    fit = fit_passive(X, 20.0 + 5.52 * X, at_duration_min=12.0)
    assert fit.predicted_mah == pytest.approx(86.24) and fit.r_squared == pytest.approx(1.0)


def test_a_guess_is_refused():
    with pytest.raises(HopstudyError, match="p.csv: 2 calibration points; the protocol needs at least 3"):
        fit_passive([20, 30], [130, 186], at_duration_min=12, source="p.csv")
    with pytest.raises(HopstudyError, match=r"R\^2 = .* below the protocol's floor 0.95"):
        fit_passive([20, 30, 40, 50], [130, 60, 200, 90], at_duration_min=12)
    with pytest.raises(HopstudyError, match="same duration"):
        fit_passive([20, 20, 20], [130, 131, 129], at_duration_min=12)


def test_prediction_band_is_the_interval_at_every_duration():
    fit = fit_passive(X, Y, at_duration_min=12.0)
    grid = np.array([0.0, 12.0, 35.0, 70.0])
    low, high = fit.prediction_band(grid)
    ols = sm.OLS(Y, sm.add_constant(X)).fit()
    frame = ols.get_prediction(sm.add_constant(grid)).summary_frame(alpha=0.05)
    np.testing.assert_allclose(low, frame["obs_ci_lower"], rtol=1e-10)
    np.testing.assert_allclose(high, frame["obs_ci_upper"], rtol=1e-10)
    assert (low[1], high[1]) == (fit.pi_low, fit.pi_high)
    assert fit_passive([20, 30], [130, 186], at_duration_min=12, min_points=2).prediction_band(grid) is None


def test_joules_per_jump_comes_from_the_experiments_view(tmp_path, protocol):
    """The one home of the energy formula: (charged - passive) mAh x 3.6 x V / jumps, in the warehouse's
    experiments view; a charge at or below the passive draw is excluded, with no energy."""
    from hopstudy.ingest_stage import ingest_paths
    from hopstudy.store.db import Warehouse

    passive = tmp_path / "passive.csv"
    passive.write_text("date,duration_min,charged_mah\n2021-02-26,20,130.4\n2021-02-26,25,158.0\n"
                       "2021-02-26,30,185.6\n2021-02-26,40,240.8\n")
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01", 110), row("D01-E02", 80, jumps=20)])
    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        small_plan(wh, protocol)
        ingest_paths(wh, [passive, sheet])
        got = wh.query_df("SELECT experiment_id, passive_mah, corrected_mah, joules_per_jump, status"
                          " FROM experiments ORDER BY experiment_id")
    # passive draw at 12 min: 20 + 5.52 x 12 = 86.24 mAh; 110 - 86.24 = 23.76 mAh;
    # 23.76 mAh x 3.6 C/mAh x 15.4 V / 25 jumps = 52.690176 J
    assert protocol.battery.conversion_voltage_v == 15.4
    assert got["passive_mah"].tolist() == pytest.approx([86.24, 86.24], rel=1e-12)
    assert got["corrected_mah"].iloc[0] == pytest.approx(23.76, rel=1e-12)
    assert got["joules_per_jump"].iloc[0] == pytest.approx(52.690176, rel=1e-12)
    assert got["status"].tolist() == ["ok", "excluded_nonpositive_charge"]
    assert pd.isna(got["joules_per_jump"].iloc[1]) and got["corrected_mah"].iloc[1] == pytest.approx(-6.24)
