"""hopstudy.stats.models against independent routes: balanced-design sums of squares by hand, nested
least-squares fits with numpy, the ANOVA (method of moments) variance estimator, statsmodels'
TTestIndPower and a Monte Carlo of Welch tests."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from hopstudy.stats import achieved_power, mixed_model_day, power_analysis, whole_design_anova

FACTORS = ["foot_radius_m", "extension_stiffness_n_per_m", "controller"]
LEVELS = {"foot_radius_m": (0.04, 0.05), "extension_stiffness_n_per_m": (850.0, 1100.0),
          "controller": ("CE", "AD")}


def design(n_days: int, reps: int, day_sd: float, resid_sd: float, seed: int) -> pd.DataFrame:
    """Every day runs every cell `reps` times: foot, stiffness and controller effects plus a day shift."""
    rng = np.random.default_rng(seed)
    rows = []
    for day in range(n_days):
        shift = rng.normal(0.0, day_sd)
        for foot, k, ctrl in itertools.product(*LEVELS.values()):
            for _ in range(reps):
                mean = 20.0 + 1.0 * (foot == 0.05) + 0.4 * (k == 1100.0) - 2.6 * (ctrl == "AD") \
                    + 0.5 * (foot == 0.05) * (ctrl == "AD")
                rows.append({"date": f"2020-03-{day + 1:02d}", "foot_radius_m": foot,
                             "extension_stiffness_n_per_m": k, "controller": ctrl,
                             "joules_per_jump": mean + shift + rng.normal(0.0, resid_sd)})
    return pd.DataFrame(rows)


def _balanced_ss(df: pd.DataFrame, y: str = "joules_per_jump") -> dict[str, float]:
    """Sums of squares of a balanced 2x2x2 factorial from marginal and cell means."""
    grand = df[y].mean()

    def ss_of(cols: list[str]) -> float:
        means = df.groupby(cols)[y].transform("mean")
        return float(((means - grand) ** 2).sum())

    ss: dict[str, float] = {}
    for r in (1, 2, 3):
        for combo in itertools.combinations(FACTORS, r):
            total = ss_of(list(combo))
            lower = sum(ss[":".join(sub)] for q in range(1, r) for sub in itertools.combinations(combo, q))
            ss[":".join(combo)] = total - lower
    cell = df.groupby(FACTORS)[y].transform("mean")
    ss["Residual"] = float(((df[y] - cell) ** 2).sum())
    return ss


def test_whole_design_anova_balanced_matches_hand_sums():
    df = design(n_days=6, reps=2, day_sd=0.0, resid_sd=0.6, seed=1)
    table = whole_design_anova(df).set_index("term")
    ss = _balanced_ss(df)
    assert list(table.index) == list(ss)
    df_resid = len(df) - 8
    mse = ss["Residual"] / df_resid
    for term, value in ss.items():
        assert table.loc[term, "sum_sq"] == pytest.approx(value, rel=1e-9, abs=1e-12), term
        if term == "Residual":
            assert table.loc[term, "df"] == df_resid and math.isnan(table.loc[term, "F"])
            continue
        f = value / mse
        assert table.loc[term, "df"] == 1.0
        assert table.loc[term, "F"] == pytest.approx(f, rel=1e-8)
        assert table.loc[term, "p_value"] == pytest.approx(stats.f.sf(f, 1, df_resid), rel=1e-6, abs=1e-300)
        assert table.loc[term, "partial_eta_squared"] == pytest.approx(value / (value + ss["Residual"]),
                                                                        rel=1e-9)
    assert table.loc["controller", "p_value"] < 1e-10
    assert (table["n_obs"] == len(df)).all() and (table["note"].iloc[:-1] == "").all()
    assert (table["anova_type"] == 2).all() and (table["response"] == "joules_per_jump").all()
    # balanced: type III equals type II
    typ3 = whole_design_anova(df, typ=3).set_index("term")
    np.testing.assert_allclose(typ3.loc[list(ss), "sum_sq"], table.loc[list(ss), "sum_sq"], rtol=1e-8)


def _dummies(df: pd.DataFrame, terms: list[tuple[str, ...]]) -> np.ndarray:
    """Intercept plus a 0/1 product column per term (two-level factors, reference = first level)."""
    cols = [np.ones(len(df))]
    for term in terms:
        col = np.ones(len(df))
        for f in term:
            col = col * (df[f] == LEVELS[f][1]).to_numpy(dtype=float)
        cols.append(col)
    return np.column_stack(cols)


def _rss(df: pd.DataFrame, terms: list[tuple[str, ...]]) -> float:
    x = _dummies(df, terms)
    y = df["joules_per_jump"].to_numpy()
    beta = np.linalg.lstsq(x, y, rcond=None)[0]
    return float(((y - x @ beta) ** 2).sum())


def test_whole_design_anova_type2_unbalanced_matches_nested_fits():
    """Type II SS of a term = RSS without it minus RSS with it, among models that keep marginality."""
    df = design(n_days=5, reps=2, day_sd=0.0, resid_sd=0.5, seed=2)
    df = df.drop(index=[0, 3, 17, 18, 40, 41, 42, 63]).reset_index(drop=True)
    table = whole_design_anova(df).set_index("term")
    f, k, c = FACTORS
    foot_ss = _rss(df, [(k,), (c,), (k, c)]) - _rss(df, [(f,), (k,), (c,), (k, c)])
    assert table.loc[f, "sum_sq"] == pytest.approx(foot_ss, rel=1e-9)
    without = [(f,), (k,), (c,), (f, k), (k, c)]
    fc_ss = _rss(df, without) - _rss(df, [*without, (f, c)])
    assert table.loc[f"{f}:{c}", "sum_sq"] == pytest.approx(fc_ss, rel=1e-9)
    two_way = [(f,), (k,), (c,), (f, k), (f, c), (k, c)]
    three_ss = _rss(df, two_way) - _rss(df, [*two_way, (f, k, c)])
    assert table.loc[f"{f}:{k}:{c}", "sum_sq"] == pytest.approx(three_ss, rel=1e-9)
    assert table.loc["Residual", "sum_sq"] == pytest.approx(_rss(df, [*two_way, (f, k, c)]), rel=1e-12)


def test_whole_design_anova_notes_empty_cells_and_single_levels():
    df = design(n_days=3, reps=2, day_sd=0.0, resid_sd=0.5, seed=3)
    holed = df[~((df.foot_radius_m == 0.05) & (df.extension_stiffness_n_per_m == 1100.0)
                 & (df.controller == "AD"))]
    table = whole_design_anova(holed)
    assert table["note"].str.contains("1 of 8 design cells are empty", regex=False, na=False).all()
    one_foot = df[df.foot_radius_m == 0.04].copy()
    one_foot.loc[one_foot.index[0], "joules_per_jump"] = np.nan
    table = whole_design_anova(one_foot)
    assert not table["term"].str.contains("foot_radius_m").any()
    assert table["note"].str.contains("single level", regex=False, na=False).all()
    assert table["note"].str.contains("1 row", regex=False, na=False).all()


def _moments(df: pd.DataFrame) -> tuple[float, float, int]:
    """ANOVA estimator for a balanced design: residual MS from cells + day as fixed effects, and
    day variance (MS_day - MS_resid) / obs per day."""
    cells = df.groupby(FACTORS)["joules_per_jump"].transform("mean")
    day_means = df.groupby("date")["joules_per_jump"].transform("mean")
    grand = df["joules_per_jump"].mean()
    resid = df["joules_per_jump"] - cells - day_means + grand
    n_days, per_day = df["date"].nunique(), len(df) // df["date"].nunique()
    ms_e = float((resid**2).sum()) / (len(df) - 8 - (n_days - 1))
    day_dev = df.groupby("date")["joules_per_jump"].mean() - grand
    ms_day = per_day * float((day_dev**2).sum()) / (n_days - 1)
    return (ms_day - ms_e) / per_day, ms_e, per_day


def test_mixed_model_recovers_known_day_effect():
    df = design(n_days=14, reps=2, day_sd=0.6, resid_sd=0.3, seed=4)
    res = mixed_model_day(df)
    day_var, ms_e, _ = _moments(df)
    # balanced data: REML equals the ANOVA estimator (when it is positive)
    assert res.day_variance == pytest.approx(day_var, rel=2e-3)
    assert res.residual_variance == pytest.approx(ms_e, rel=2e-3)
    assert 0.1 < res.day_variance < 0.8  # true 0.36
    assert res.converged and not res.boundary and res.note == ""
    assert res.lrt_pvalue < 1e-6 and res.n_days == 14 and res.n_obs == len(df)
    assert res.day_share == pytest.approx(res.day_variance / (res.day_variance + res.residual_variance))
    fe = res.fixed_effects.set_index("term")
    # balanced: GLS fixed effects are the OLS ones; a within-day contrast has SE sqrt(s2 (1/r + 1/r))
    assert res.max_abs_diff_vs_ols < 1e-6
    per_cell = 14 * 2
    assert fe.loc["controller[T.AD]", "std_error"] == pytest.approx(math.sqrt(ms_e * 2 / per_cell), rel=2e-3)
    assert fe.loc["controller[T.AD]", "estimate"] == pytest.approx(-2.6, abs=0.25)
    assert list(fe.columns) == ["estimate", "std_error", "z", "p_value", "ci_low", "ci_high", "ols_estimate"]


def test_mixed_model_zero_day_variance_is_flagged_as_boundary():
    df = design(n_days=10, reps=2, day_sd=0.0, resid_sd=0.3, seed=5)
    cells = df.groupby(FACTORS)["joules_per_jump"].transform("mean")
    resid = df["joules_per_jump"] - cells
    df["joules_per_jump"] = cells + resid - resid.groupby(df["date"]).transform("mean")
    day_var, _, _ = _moments(df)
    assert day_var < 0  # the moment estimate is negative: the REML optimum is at zero
    res = mixed_model_day(df)
    assert res.boundary and res.day_variance < 1e-4 * res.residual_variance
    assert "day variance estimated as zero (the edge of its range" in res.note and "OLS" in res.note
    assert res.max_abs_diff_vs_ols < 1e-6
    assert res.lrt_statistic == pytest.approx(0.0, abs=1e-6) and res.lrt_pvalue > 0.4
    rows = res.to_frame()
    assert len(rows) == 8 and rows["boundary"].all() and rows["warnings"].str.contains("boundary", regex=False, na=False).all()


def test_a_boundary_warning_with_a_positive_day_variance_is_not_called_zero():
    """Three days, one replicate: statsmodels warns "the MLE may be on the boundary" (from the ML refit
    for the likelihood-ratio test, which puts the day variance at zero) while the REML day variance is
    clearly positive (12 % of the total). The result is not flagged as at the boundary, and the note says
    which fit is at zero, never "~0"."""
    df = design(n_days=3, reps=1, day_sd=0.8, resid_sd=1.6, seed=2)
    res = mixed_model_day(df)
    assert any("boundary" in w for w in res.warnings)  # the case: statsmodels warned
    assert res.day_variance > 0.1 * res.residual_variance
    assert not res.boundary and not res.to_frame()["boundary"].any()
    assert ("the maximum-likelihood refit used for the likelihood-ratio test puts the day variance at zero"
            in res.note)
    assert "~0" not in res.note and "reduces to OLS" not in res.note


def test_mixed_model_needs_two_days():
    df = design(n_days=1, reps=3, day_sd=0.0, resid_sd=0.3, seed=6)
    res = mixed_model_day(df)
    assert "at least 2 days" in res.note and res.fixed_effects.empty and not res.ok
    assert res.to_frame()["note"].tolist() == [res.note]
    assert math.isnan(res.day_variance)


def test_power_analysis_equal_sds_matches_statsmodels():
    from statsmodels.stats.power import TTestIndPower

    table = power_analysis(ce_sd=1.2, ad_sd=1.2, mean_ce=20.0)
    assert list(table["savings_frac"]) == [0.05, 0.10, 0.15]
    for row in table.itertuples():
        d = 20.0 * row.savings_frac / 1.2
        n_sm = TTestIndPower().solve_power(effect_size=d, alpha=0.05, power=0.8, ratio=1.0)
        assert row.n_ce == row.n_ad == math.ceil(n_sm)
        assert row.effect_size_d == pytest.approx(d)
        assert row.achieved_power >= 0.8
        sm_power = TTestIndPower().power(d, row.n_ce, 0.05, ratio=1.0)
        assert row.achieved_power == pytest.approx(sm_power, rel=1e-8)
        below = achieved_power(row.n_ce - 1, row.n_ad - 1, 1.2, 1.2, 20.0, row.savings_frac)
        assert below.power < 0.8
        assert row.note == ""


def test_achieved_power_unequal_sds_matches_monte_carlo_welch():
    rng = np.random.default_rng(8)
    n_ce, n_ad, sd_ce, sd_ad = 8, 20, 2.0, 0.8
    res = achieved_power(n_ce, n_ad, sd_ce, sd_ad, mean_ce=20.0, savings_frac=0.08)
    ce = rng.normal(20.0, sd_ce, (6000, n_ce))
    ad = rng.normal(20.0 * 0.92, sd_ad, (6000, n_ad))
    simulated = float((stats.ttest_ind(ce, ad, axis=1, equal_var=False).pvalue < 0.05).mean())
    assert res.power == pytest.approx(simulated, abs=0.025)  # Monte Carlo SE ~ 0.0065
    va, vb = sd_ce**2 / n_ce, sd_ad**2 / n_ad
    assert res.df == pytest.approx((va + vb) ** 2 / (va**2 / (n_ce - 1) + vb**2 / (n_ad - 1)))
    assert res.noncentrality == pytest.approx(1.6 / math.sqrt(va + vb))


def test_power_analysis_ratio_and_degenerate_rows():
    table = power_analysis(1.0, 1.0, 20.0, savings_fracs=(0.0, 0.1), ratio=5.0)
    zero, ten = table.iloc[0], table.iloc[1]
    assert "cannot be detected" in zero["note"] and pd.isna(zero["n_ce"])
    assert ten["n_ad"] == math.ceil(5 * ten["n_ce"]) and ten["achieved_power"] >= 0.8
    flat = power_analysis(0.0, 0.0, 20.0, savings_fracs=(0.1,))
    assert "zero" in flat.iloc[0]["note"] and pd.isna(flat.iloc[0]["n_ce"])
    few = achieved_power(1, 5, 1.0, 1.0, 20.0, 0.1)
    assert "at least 2" in few.note and math.isnan(few.power)


def test_power_at_a_huge_noncentrality_is_one_not_nan():
    from hopstudy.stats.models import achieved_power, power_analysis

    res = achieved_power(10, 50, 0.01, 0.01, 40.0, 0.15)
    assert res.noncentrality > 1000 and res.power == 1.0 and res.note == ""
    table = power_analysis(0.01, 0.01, 40.0)
    assert (table["n_ce"] == 2).all() and (table["achieved_power"] == 1.0).all()
