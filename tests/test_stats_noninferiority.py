"""hopstudy.stats.noninferiority against values worked out by hand (exact sums of squares on small
integer data, then scipy's t distribution), statsmodels' Welch route, and its degenerate cases."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from hopstudy.errors import HopstudyError
from hopstudy.stats import compare_two, noninferiority

# mean 11.5, SS 5 (deviations -1.5, 0.5, -0.5, 1.5); mean 13, SS 10 (deviations -1, 1, 0, 2, -2).
A = [10.0, 12.0, 11.0, 13.0]
B = [12.0, 14.0, 13.0, 15.0, 11.0]
DF = 7
SE = math.sqrt(15 / 7 * (1 / 4 + 1 / 5))  # pooled variance 15/7, so SE^2 = 27/28


@pytest.mark.parametrize(("margin", "noninferior"), [(1.0, False), (4.0, True)])
def test_pooled_noninferiority_by_hand(margin, noninferior):
    """diff = -1.5; t = (diff + margin) / SE on 7 df; the F-test (var 5/3 vs 5/2) keeps equal variances."""
    res = noninferiority(A, B, margin, alpha=0.05)
    t_lower = (-1.5 + margin) / SE
    t_upper = (-1.5 - margin) / SE
    assert res.usevar == "pooled" and res.df == DF and (res.n_a, res.n_b) == (4, 5)
    assert res.mean_diff == pytest.approx(-1.5, rel=1e-15)
    assert res.statistic == pytest.approx(t_lower, rel=1e-12)
    assert res.pvalue == pytest.approx(stats.t.sf(t_lower, DF), rel=1e-12)
    assert res.equivalence_pvalue == pytest.approx(max(stats.t.sf(t_lower, DF), stats.t.cdf(t_upper, DF)),
                                                   rel=1e-12)
    assert res.mean_diff_ci_low == pytest.approx(-1.5 - stats.t.ppf(0.95, DF) * SE, rel=1e-12)
    assert res.noninferior is noninferior and res.margin == margin and res.alpha == 0.05 and res.note == ""
    # the verdict and the one-sided bound say the same thing
    assert (res.mean_diff_ci_low > -margin) is noninferior


def test_margin_four_numbers():
    """The margin-4 case in plain numbers: t = 2.5 / sqrt(27/28) = 2.54588, p = 0.0191669 on 7 df."""
    res = noninferiority(A, B, 4.0)
    assert res.statistic == pytest.approx(2.5 * math.sqrt(28 / 27), rel=1e-12)
    assert res.statistic == pytest.approx(2.54588, abs=5e-6)
    assert res.pvalue == pytest.approx(0.0191669, abs=1e-7)


def test_the_variance_follows_the_procedure_as_compare_two_does():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.30, 0.002, 40), rng.normal(0.30, 0.02, 40)  # variances differ: F-test rejects
    assert compare_two(a, b).test == "welch"
    res = noninferiority(a, b, 0.01)
    assert res.usevar == "unequal"
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    t = (a.mean() - b.mean() + 0.01) / math.sqrt(va + vb)
    assert res.df == pytest.approx(df, rel=1e-10) and res.pvalue == pytest.approx(stats.t.sf(t, df), rel=1e-9)
    assert noninferiority(a, b, 0.01, procedure="student").usevar == "pooled"
    assert noninferiority(A, B, 1.0, procedure="welch").usevar == "unequal"


def test_equivalence_p_is_never_below_the_noninferiority_p():
    rng = np.random.default_rng(5)
    for _ in range(20):
        a, b = rng.normal(0, 1, 15), rng.normal(rng.normal(0, 1), 1, 12)
        res = noninferiority(a, b, 0.5)
        assert res.equivalence_pvalue >= res.pvalue


@pytest.mark.parametrize(("a", "b", "why"), [
    ([1.0], [2.0, 3.0], "need at least 2 values per group (n_a=1, n_b=2)"),
    ([], [2.0, 3.0], "need at least 2 values per group (n_a=0, n_b=2)"),
    ([np.nan, 1.0], [2.0, 3.0], "need at least 2 values per group (n_a=1, n_b=2)"),
    ([2.0, 2.0, 2.0], [3.0, 3.0], "both groups have zero variance"),
])
def test_no_test_possible_is_nan_with_a_reason(a, b, why):
    res = noninferiority(a, b, 1.0)
    assert math.isnan(res.pvalue) and math.isnan(res.equivalence_pvalue) and math.isnan(res.statistic)
    assert res.noninferior is None and res.usevar is None
    assert res.note.startswith("no non-inferiority test possible") and why in res.note


def test_one_constant_group_is_tested_with_welch():
    res = noninferiority([5.0, 5.0, 5.0, 5.0], [1.0, 2.0, 3.0, 4.0], 1.0)
    assert res.usevar == "unequal" and res.df == pytest.approx(3.0) and res.noninferior is True
    t = (5.0 - 2.5 + 1.0) / math.sqrt(np.var([1, 2, 3, 4], ddof=1) / 4)
    assert res.pvalue == pytest.approx(stats.t.sf(t, 3), rel=1e-10)


def test_nans_are_dropped_counted_and_the_result_is_a_frozen_row():
    res = noninferiority([*A, np.nan], [np.nan, *B], 1.0)
    assert res.nan_dropped == 2 and "2 NaN value(s) dropped" in res.note
    assert res.pvalue == pytest.approx(noninferiority(A, B, 1.0).pvalue, rel=1e-15)
    row = res.as_row()
    assert row["noninferior"] is False and row["equivalence_pvalue"] == res.equivalence_pvalue
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.pvalue = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("margin", [0.0, -1.0, math.nan, math.inf, True, "10 mm", None])
def test_bad_margin_is_refused(margin):
    with pytest.raises(HopstudyError, match="margin must be a positive number"):
        noninferiority(A, B, margin)


def test_bad_alpha_and_procedure_are_refused():
    with pytest.raises(HopstudyError, match="alpha must be between 0 and 1"):
        noninferiority(A, B, 1.0, alpha=5)
    with pytest.raises(HopstudyError, match="unknown procedure"):
        noninferiority(A, B, 1.0, procedure="pooled")
