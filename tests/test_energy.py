"""Passive-draw fit and joules per jump against independent references."""

from __future__ import annotations

import numpy as np
import pytest
import statsmodels.api as sm

from hopstudy.energy import fit_passive, joules_per_jump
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


def test_joules_per_jump_and_nonpositive_exclusion():
    assert joules_per_jump(18.0, 15.4, 25) == pytest.approx(18.0 * 3.6 * 15.4 / 25)
    assert joules_per_jump(0.0, 15.4, 25) is None and joules_per_jump(-3.0, 15.4, 25) is None
