"""hopstudy.stats.core against independent routes: hand formulas with numpy/math, explicit loops,
scipy.stats and statsmodels where the implementation does not use them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from hopstudy.errors import HopstudyError
from hopstudy.stats import (
    adjust_pvalues,
    anova_oneway,
    cohens_d,
    compare_two,
    eta_squared,
    hedges_g,
    omega_squared,
    percent_savings,
    variance_f_test,
)


def sample(n: int, mean: float, sd: float) -> np.ndarray:
    """Deterministic sample with exactly this mean and SD (ddof 1): scaled normal quantiles."""
    z = stats.norm.ppf((np.arange(1, n + 1) - 0.5) / n)
    z = (z - z.mean()) / z.std(ddof=1)
    return mean + sd * z


def nan_fields(result) -> list[str]:
    return [f.name for f in dataclasses.fields(result)
            if isinstance(getattr(result, f.name), float) and math.isnan(getattr(result, f.name))]


def assert_explained(result) -> None:
    """A NaN field only ever comes with a note saying why."""
    if nan_fields(result):
        assert result.note, nan_fields(result)


# ---------------------------------------------------------------- one-way ANOVA


def test_anova_matches_hand_loop_and_scipy():
    rng = np.random.default_rng(7)
    groups = [rng.normal(10 + i * 0.3, 1 + 0.2 * i, n) for i, n in enumerate((8, 11, 9, 14))]
    res = anova_oneway(groups)
    values = [v for g in groups for v in g]
    grand = sum(values) / len(values)
    ss_b = ss_w = 0.0
    for g in groups:
        m = sum(g) / len(g)
        ss_b += len(g) * (m - grand) ** 2
        for v in g:
            ss_w += (v - m) ** 2
    df_b, df_w = len(groups) - 1, len(values) - len(groups)
    assert res.ss_between == pytest.approx(ss_b, rel=1e-12)
    assert res.ss_within == pytest.approx(ss_w, rel=1e-12)
    assert (res.df_between, res.df_within, res.k_groups, res.n_total) == (3, 38, 4, 42)
    ref = stats.f_oneway(*groups)
    assert res.statistic == pytest.approx(ref.statistic, rel=1e-12)
    assert res.pvalue == pytest.approx(ref.pvalue, rel=1e-10)
    ms_w = ss_w / df_w
    assert res.eta_squared == res.r_squared == pytest.approx(ss_b / (ss_b + ss_w), rel=1e-12)
    assert res.omega_squared == pytest.approx((ss_b - df_b * ms_w) / (ss_b + ss_w + ms_w), rel=1e-12)
    assert res.group_n == (8, 11, 9, 14)
    assert res.group_means == pytest.approx([float(np.mean(g)) for g in groups], rel=1e-14)
    assert res.group_sds == pytest.approx([float(np.std(g, ddof=1)) for g in groups], rel=1e-12)
    assert res.group_ses == pytest.approx([float(stats.sem(g)) for g in groups], rel=1e-12)
    assert res.note == "" and not nan_fields(res)


def test_anova_effect_ci_inverts_noncentral_f():
    groups = [sample(10, 0.0, 1.0), sample(10, 0.8, 1.0), sample(10, 1.5, 1.0)]
    res = anova_oneway(groups)
    n = res.n_total
    lam_lo = n * res.omega_squared_ci_low / (1 - res.omega_squared_ci_low)
    lam_hi = n * res.omega_squared_ci_high / (1 - res.omega_squared_ci_high)
    assert stats.ncf.cdf(res.statistic, 2, 27, lam_lo) == pytest.approx(0.975, abs=1e-8)
    assert stats.ncf.cdf(res.statistic, 2, 27, lam_hi) == pytest.approx(0.025, abs=1e-8)
    assert res.omega_squared_ci_low < res.omega_squared < res.omega_squared_ci_high
    # an F below the central 97.5% point cannot exclude zero: the lower limit is exactly 0
    weak = anova_oneway([sample(10, 0.0, 1.0), sample(10, 0.1, 1.0), sample(10, 0.2, 1.0)])
    assert weak.pvalue > 0.025 and weak.omega_squared_ci_low == 0.0


def test_anova_mapping_and_nan_dropped():
    res = anova_oneway({186: [1.0, 2.0, np.nan, 3.0], 352: [2.0, 3.0, 4.0], 518: [np.nan, 5.0, 6.0, 7.0]})
    ref = anova_oneway([[1, 2, 3], [2, 3, 4], [5, 6, 7]])
    assert res.statistic == ref.statistic and res.nan_dropped == 2 and ref.nan_dropped == 0
    assert "2 NaN" in res.note
    # F = (26/2)/(6/6) by hand
    assert ref.statistic == pytest.approx(13.0, rel=1e-14)
    assert ref.pvalue == pytest.approx(stats.f.sf(13.0, 2, 6), rel=1e-12)


def test_anova_is_shift_invariant_far_from_zero():
    base = [sample(7, 0.0, 0.01), sample(7, 0.02, 0.01), sample(7, 0.005, 0.01)]
    near = anova_oneway(base)
    far = anova_oneway([g + 1e6 for g in base])
    assert far.statistic == pytest.approx(near.statistic, rel=1e-7)


@pytest.mark.parametrize(("groups", "why"), [
    ([[1.0, 2.0, 3.0]], "at least 2 groups"),
    ([], "at least 2 groups"),
    ([[1.0, 2.0], []], "no values"),
    ([[np.nan, np.nan], [np.nan]], "no values"),
    ([[1.0], [2.0]], "no within-group degrees of freedom"),
    ([[4.0, 4.0], [4.0, 4.0, 4.0]], "all values are equal"),
    ([[1.0, 1.0], [2.0, 2.0]], "zero within-group variance"),
])
def test_anova_degenerate(groups, why):
    res = anova_oneway(groups)
    assert why in res.note
    assert math.isnan(res.statistic) and math.isnan(res.pvalue)
    assert not res.ok
    assert_explained(res)


def test_anova_singleton_group_is_tested_with_a_note():
    res = anova_oneway([[1.0, 2.0, 3.0], [5.0]])
    assert res.statistic == pytest.approx(stats.f_oneway([1.0, 2.0, 3.0], [5.0]).statistic, rel=1e-12)
    assert "single value" in res.note


def test_eta_and_omega_squared_functions_agree_with_anova():
    groups = [sample(6, 1.0, 0.5), sample(6, 1.4, 0.5)]
    res = anova_oneway(groups)
    eta, omega = eta_squared(groups), omega_squared(groups)
    assert eta.estimate == res.eta_squared and omega.estimate == res.omega_squared
    assert (eta.ci_low, eta.ci_high) == (res.omega_squared_ci_low, res.omega_squared_ci_high)
    # two groups: eta^2 = t^2 / (t^2 + df)
    t = stats.ttest_ind(*groups).statistic
    assert eta.estimate == pytest.approx(t**2 / (t**2 + 10), rel=1e-12)


# ---------------------------------------------------------------- variance F-test


def test_variance_f_test_hand_formula():
    a, b = sample(9, 5.0, 2.0), sample(13, 5.0, 1.0)
    res = variance_f_test(a, b)
    f = np.var(a, ddof=1) / np.var(b, ddof=1)
    assert res.statistic == pytest.approx(4.0, rel=1e-12) and res.statistic == pytest.approx(f, rel=1e-12)
    assert (res.df_num, res.df_den) == (8, 12)
    cdf, sf = stats.f.cdf(f, 8, 12), stats.f.sf(f, 8, 12)
    assert res.pvalue == pytest.approx(2 * min(cdf, sf), rel=1e-12)
    swapped = variance_f_test(b, a)
    assert swapped.statistic == pytest.approx(0.25, rel=1e-12)
    assert swapped.pvalue == pytest.approx(res.pvalue, rel=1e-10)


def test_variance_f_test_equal_variances_gives_p_one():
    res = variance_f_test(sample(8, 0.0, 1.0), sample(8, 3.0, 1.0))
    assert res.statistic == pytest.approx(1.0) and res.pvalue == pytest.approx(1.0) and res.pvalue <= 1.0


@pytest.mark.parametrize(("a", "b", "why"), [
    ([1.0], [1.0, 2.0], "at least 2 values"),
    ([], [], "at least 2 values"),
    ([np.nan, np.nan], [1.0, 2.0], "at least 2 values"),
    ([3.0, 3.0], [3.0, 3.0, 3.0], "all values are equal"),
    ([3.0, 3.0], [4.0, 4.0], "both groups have zero variance"),
])
def test_variance_f_test_degenerate(a, b, why):
    res = variance_f_test(a, b)
    assert why in res.note and math.isnan(res.pvalue)
    assert_explained(res)


def test_variance_f_test_one_zero_variance_rejects_equality():
    res = variance_f_test([1.0, 2.0, 3.0], [5.0, 5.0, 5.0])
    assert res.statistic == math.inf and res.pvalue == 0.0 and "zero variance" in res.note


# ---------------------------------------------------------------- paper's two-sample procedure


def test_compare_two_student_branch_matches_scipy():
    a, b = sample(12, 10.0, 1.0), sample(10, 11.2, 1.2)
    res = compare_two(a, b)
    assert res.f_test.pvalue >= 0.05 and res.test == "student"
    ref = stats.ttest_ind(a, b, equal_var=True)
    assert res.statistic == res.student_statistic == pytest.approx(ref.statistic, rel=1e-12)
    assert res.pvalue == res.student_pvalue == pytest.approx(ref.pvalue, rel=1e-10)
    assert res.df == 20.0
    ci = ref.confidence_interval(0.95)
    assert (res.mean_diff_ci_low, res.mean_diff_ci_high) == pytest.approx((ci.low, ci.high), rel=1e-10)
    welch = stats.ttest_ind(a, b, equal_var=False)
    assert res.welch_statistic == pytest.approx(welch.statistic, rel=1e-12)
    assert res.welch_pvalue == pytest.approx(welch.pvalue, rel=1e-10)
    assert res.welch_df == pytest.approx(welch.df, rel=1e-12)
    assert (res.n_a, res.n_b) == (12, 10)
    assert res.mean_diff == pytest.approx(-1.2, abs=1e-12)
    assert (res.sd_a, res.sd_b) == pytest.approx((1.0, 1.2), rel=1e-12)
    assert (res.se_a, res.se_b) == pytest.approx((1 / math.sqrt(12), 1.2 / math.sqrt(10)), rel=1e-12)
    assert res.note == "" and not nan_fields(res)


def test_f_test_flips_student_to_welch_and_changes_conclusion():
    """Small group with the large variance: pooled Student is anti-conservative and significant,
    Welch is not; the paper's procedure rejects equal variances and so reports Welch."""
    a, b = sample(40, 0.0, 1.0), sample(8, 3.5, 5.0)
    res = compare_two(a, b)
    f = 1.0 / 25.0
    assert res.f_test.statistic == pytest.approx(f, rel=1e-12)
    assert res.f_test.pvalue == pytest.approx(2 * stats.f.cdf(f, 39, 7), rel=1e-10)
    assert res.f_test.pvalue < 0.05 and res.test == "welch"
    student = stats.ttest_ind(a, b, equal_var=True)
    welch = stats.ttest_ind(a, b, equal_var=False)
    assert res.student_pvalue == pytest.approx(student.pvalue, rel=1e-10) and student.pvalue < 0.05
    assert res.welch_pvalue == pytest.approx(welch.pvalue, rel=1e-10) and welch.pvalue > 0.05
    assert res.pvalue == res.welch_pvalue and res.statistic == res.welch_statistic
    va, vb = 1.0 / 40, 25.0 / 8
    assert res.df == pytest.approx((va + vb) ** 2 / (va**2 / 39 + vb**2 / 7), rel=1e-12)
    ci = welch.confidence_interval(0.95)
    assert (res.mean_diff_ci_low, res.mean_diff_ci_high) == pytest.approx((ci.low, ci.high), rel=1e-10)
    # with alpha so small the F-test no longer rejects, Student runs and the conclusion flips back
    strict = compare_two(a, b, alpha=1e-13)
    assert strict.test == "student" and strict.pvalue < 0.05


def test_compare_two_procedure_reports_the_declared_test_with_its_interval():
    """A protocol may declare Welch (or Student) for every comparison: the reported test, statistic,
    p, df and mean-difference CI are then that test's, whatever the F-test says."""
    a, b = sample(40, 0.0, 1.0), sample(8, 3.5, 5.0)
    student = compare_two(a, b, procedure="student")
    ref = stats.ttest_ind(a, b, equal_var=True)
    assert student.test == "student" and student.f_test.pvalue < 0.05
    assert student.pvalue == student.student_pvalue == pytest.approx(ref.pvalue, rel=1e-10)
    assert student.df == 46.0
    ci = ref.confidence_interval(0.95)
    assert (student.mean_diff_ci_low, student.mean_diff_ci_high) == pytest.approx((ci.low, ci.high), rel=1e-10)
    c, d = sample(12, 10.0, 1.0), sample(10, 11.2, 1.2)
    welch = compare_two(c, d, alpha=0.1, procedure="welch")
    ref = stats.ttest_ind(c, d, equal_var=False)
    assert welch.test == "welch" and welch.f_test.pvalue >= 0.1
    assert welch.statistic == welch.welch_statistic == pytest.approx(ref.statistic, rel=1e-12)
    ci = ref.confidence_interval(0.90)
    assert (welch.mean_diff_ci_low, welch.mean_diff_ci_high) == pytest.approx((ci.low, ci.high), rel=1e-10)
    assert compare_two(c, d).test == "student"
    with pytest.raises(HopstudyError, match="unknown procedure 'welsh'"):
        compare_two(c, d, procedure="welsh")


def test_compare_two_effect_sizes():
    a, b = sample(15, 12.0, 2.0), sample(20, 10.0, 2.0)
    res = compare_two(a, b)
    d = 2.0 / 2.0
    df = 33
    j_exact = math.gamma(df / 2) / (math.sqrt(df / 2) * math.gamma((df - 1) / 2))
    assert res.cohens_d == pytest.approx(d, rel=1e-12)
    assert res.hedges_g == pytest.approx(j_exact * d, rel=1e-12)
    assert res.hedges_g == pytest.approx(d * (1 - 3 / (4 * df - 1)), rel=1e-4)  # Hedges' approximation
    # the CI inverts the noncentral t at the observed t
    scale = math.sqrt(15 * 20 / 35)
    t_obs = d * scale
    lo, hi = res.hedges_g_ci_low / j_exact * scale, res.hedges_g_ci_high / j_exact * scale
    assert stats.nct.cdf(t_obs, df, lo) == pytest.approx(0.975, abs=1e-9)
    assert stats.nct.cdf(t_obs, df, hi) == pytest.approx(0.025, abs=1e-9)


def test_hedges_g_ci_close_to_normal_approximation_for_large_n():
    a, b = sample(400, 0.3, 1.0), sample(500, 0.0, 1.0)
    g = hedges_g(a, b)
    d = cohens_d(a, b)
    se = math.sqrt((900) / (400 * 500) + d.estimate**2 / (2 * 900))
    assert (g.ci_low, g.ci_high) == pytest.approx((g.estimate - 1.96 * se, g.estimate + 1.96 * se), rel=0.01)
    assert d.estimate == pytest.approx(0.3, rel=1e-12) and g.estimate < d.estimate
    # sign follows a - b; CI of (b, a) mirrors
    back = hedges_g(b, a)
    assert (back.estimate, back.ci_low, back.ci_high) == pytest.approx((-g.estimate, -g.ci_high, -g.ci_low))


@pytest.mark.parametrize(("a", "b", "why"), [
    ([1.0], [2.0, 3.0], "at least 2 values"),
    ([], [2.0, 3.0], "at least 2 values"),
    ([np.nan, np.nan, np.nan], [np.nan], "at least 2 values"),
    ([2.0, 2.0, 2.0], [2.0, 2.0], "all values are equal"),
    ([2.0, 2.0, 2.0], [3.0, 3.0], "both groups have zero variance"),
])
def test_compare_two_degenerate(a, b, why):
    res = compare_two(a, b)
    assert res.note.startswith("no t-test possible") and why in res.note
    assert res.test is None and math.isnan(res.pvalue) and math.isnan(res.hedges_g)
    assert_explained(res)
    assert_explained(res.f_test)


@pytest.mark.filterwarnings("ignore:Precision loss:RuntimeWarning")
def test_compare_two_one_constant_group_runs_welch():
    res = compare_two([5.0, 5.0, 5.0, 5.0], [1.0, 2.0, 3.0, 4.0])
    assert res.test == "welch" and "zero variance" in res.note
    ref = stats.ttest_ind([5.0] * 4, [1.0, 2.0, 3.0, 4.0], equal_var=False)
    assert res.pvalue == pytest.approx(ref.pvalue, rel=1e-10)


def test_compare_two_counts_nans_and_flattens_to_a_row():
    res = compare_two([1.0, np.nan, 2.0, 3.0], [2.0, 3.0, 4.0, np.nan, np.nan])
    assert res.nan_dropped == 3 and res.n_a == 3 and res.n_b == 3 and "3 NaN" in res.note
    assert res.pvalue == pytest.approx(stats.ttest_ind([1, 2, 3], [2, 3, 4]).pvalue, rel=1e-10)
    row = res.as_row()
    assert row["f_test_pvalue"] == res.f_test.pvalue and row["test"] == "student"
    assert row["welch_pvalue"] == res.welch_pvalue and "f_test" not in row
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.pvalue = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("bad", [[[1.0, 2.0], [3.0, 4.0]], ["a", "b"], [1.0, math.inf]])
def test_bad_input_raises_hopstudy_error(bad):
    with pytest.raises(HopstudyError):
        compare_two(bad, [1.0, 2.0, 3.0])


# ---------------------------------------------------------------- percent savings


CE, AD = sample(12, 20.0, 1.5), sample(50, 17.4, 1.8)


def _hand_delta(ce, ad, z):
    mc, ma = np.mean(ce), np.mean(ad)
    vc, va = np.var(ce, ddof=1) / len(ce), np.var(ad, ddof=1) / len(ad)
    s = 1 - ma / mc
    se = math.sqrt(va / mc**2 + ma**2 * vc / mc**4)
    return s, se, mc, ma, vc, va


def test_savings_point_estimate_and_delta():
    res = percent_savings(CE, AD, method="delta")
    z = stats.norm.ppf(0.975)
    s, se, *_ = _hand_delta(CE, AD, z)
    assert res.savings_pct == pytest.approx(13.0, rel=1e-12)
    assert res.savings_pct == pytest.approx(100 * (20.0 - 17.4) / 20.0, rel=1e-12)
    assert res.se_pct == pytest.approx(100 * se, rel=1e-12)
    assert (res.ci_low_pct, res.ci_high_pct) == pytest.approx((100 * (s - z * se), 100 * (s + z * se)),
                                                              rel=1e-12)
    assert (res.n_ce, res.n_ad, res.method, res.seed) == (12, 50, "delta", None)


def test_fieller_interval_is_the_set_where_the_pivot_is_within_z():
    """Fieller's CI for r = mA/mC is {r : |mA - r mC| <= z sqrt(vA + r^2 vC)}: at its ends the pivot is
    exactly z and just inside it is below z. Checked with numpy.roots too."""
    res = percent_savings(CE, AD, method="fieller")
    z = stats.norm.ppf(0.975)
    _, _, mc, ma, vc, va = _hand_delta(CE, AD, z)

    def pivot(r):
        return abs(ma - r * mc) / math.sqrt(va + r * r * vc)

    r_lo, r_hi = 1 - res.ci_high_pct / 100, 1 - res.ci_low_pct / 100
    assert pivot(r_lo) == pytest.approx(z, rel=1e-10) and pivot(r_hi) == pytest.approx(z, rel=1e-10)
    assert pivot(r_lo + 1e-4) < z and pivot(r_hi - 1e-4) < z
    assert pivot(r_lo - 1e-4) > z and pivot(r_hi + 1e-4) > z
    roots = np.sort(np.roots([mc**2 - z**2 * vc, -2 * ma * mc, ma**2 - z**2 * va]))
    assert (r_lo, r_hi) == pytest.approx(tuple(roots), rel=1e-12)
    assert res.g == pytest.approx(z**2 * vc / mc**2, rel=1e-12)


def test_fieller_delta_bootstrap_on_one_example():
    """Low-noise CE, n = 12 vs 50: the three intervals agree to a fraction of a point, Fieller is
    asymmetric (longer above), delta symmetric, and the bootstrap is reproducible from its seed."""
    fieller = percent_savings(CE, AD, method="fieller")
    delta = percent_savings(CE, AD, method="delta")
    boot = percent_savings(CE, AD, method="bootstrap", seed=11, n_boot=4000)
    for r in (fieller, delta, boot):
        assert r.savings_pct == pytest.approx(13.0, rel=1e-12)
        assert r.ci_low_pct < 13.0 < r.ci_high_pct
        assert r.ci_low_pct == pytest.approx(delta.ci_low_pct, abs=0.5)
        assert r.ci_high_pct == pytest.approx(delta.ci_high_pct, abs=0.5)
    assert delta.ci_high_pct - 13.0 == pytest.approx(13.0 - delta.ci_low_pct, rel=1e-9)
    assert 13.0 - fieller.ci_low_pct > fieller.ci_high_pct - 13.0
    again = percent_savings(CE, AD, method="bootstrap", seed=11, n_boot=4000)
    other = percent_savings(CE, AD, method="bootstrap", seed=12, n_boot=4000)
    assert (again.ci_low_pct, again.ci_high_pct) == (boot.ci_low_pct, boot.ci_high_pct)
    assert (other.ci_low_pct, other.ci_high_pct) != (boot.ci_low_pct, boot.ci_high_pct)
    assert (boot.seed, boot.n_boot) == (11, 4000)


def test_bootstrap_interval_matches_an_explicit_loop_in_distribution():
    """An explicit resampling loop with its own generator gives the same percentile interval to within
    Monte Carlo error (about 0.15 points for 4000 resamples here)."""
    rng = np.random.default_rng(2024)
    draws = []
    for _ in range(4000):
        c = rng.choice(CE, size=CE.size, replace=True)
        a = rng.choice(AD, size=AD.size, replace=True)
        draws.append(100 * (1 - a.mean() / c.mean()))
    lo, hi = np.percentile(draws, [2.5, 97.5])
    boot = percent_savings(CE, AD, method="bootstrap", seed=0, n_boot=4000)
    assert boot.ci_low_pct == pytest.approx(lo, abs=0.3) and boot.ci_high_pct == pytest.approx(hi, abs=0.3)


def test_fieller_unbounded_is_explained_not_silent():
    ce, ad = sample(3, 1.0, 1.5), sample(5, 0.8, 0.3)
    res = percent_savings(ce, ad, method="fieller")
    z = stats.norm.ppf(0.975)
    assert res.g == pytest.approx(z**2 * (1.5**2 / 3) / 1.0, rel=1e-12) and res.g >= 1
    assert math.isnan(res.ci_low_pct) and math.isnan(res.ci_high_pct)
    assert "unbounded" in res.note and "g = " in res.note
    assert res.savings_pct == pytest.approx(20.0, rel=1e-12)
    delta = percent_savings(ce, ad, method="delta")
    assert math.isfinite(delta.ci_low_pct) and delta.note == ""


def test_savings_confidence_level_uses_normal_quantile():
    narrow = percent_savings(CE, AD, method="delta", confidence=0.80)
    wide = percent_savings(CE, AD, method="delta", confidence=0.95)
    ratio = (narrow.ci_high_pct - narrow.ci_low_pct) / (wide.ci_high_pct - wide.ci_low_pct)
    assert ratio == pytest.approx(stats.norm.ppf(0.9) / stats.norm.ppf(0.975), rel=1e-12)


@pytest.mark.parametrize(("ce", "ad", "why"), [
    ([20.0], [17.0, 18.0], "at least 2 values"),
    ([], [17.0, 18.0], "at least 2 values"),
    ([np.nan, np.nan], [np.nan, np.nan], "at least 2 values"),
    ([1.0, -1.0], [0.5, 0.6], "mean CE is zero"),
])
@pytest.mark.parametrize("method", ["fieller", "delta", "bootstrap"])
def test_savings_degenerate(ce, ad, why, method):
    res = percent_savings(ce, ad, method=method)
    assert why in res.note and math.isnan(res.ci_low_pct)
    assert_explained(res)


def test_savings_zero_variance_gives_zero_width_with_note():
    res = percent_savings([10.0, 10.0, 10.0], [9.0, 9.0], method="fieller")
    assert res.ci_low_pct == pytest.approx(10.0) and res.ci_high_pct == pytest.approx(10.0)
    assert "zero width" in res.note


def test_savings_bad_method():
    with pytest.raises(HopstudyError):
        percent_savings(CE, AD, method="jackknife")


# ---------------------------------------------------------------- multiple comparisons


P_WITH_NAN = [0.01, np.nan, 0.04, 0.03, 0.005, 0.20]


def test_holm_by_hand_with_nan():
    # m = 5 non-NaN tests; sorted 0.005, 0.01, 0.03, 0.04, 0.20 times 5, 4, 3, 2, 1
    # = 0.025, 0.04, 0.09, 0.08, 0.20; running max 0.025, 0.04, 0.09, 0.09, 0.20
    adj = adjust_pvalues(P_WITH_NAN, "holm")
    expected = [0.04, np.nan, 0.09, 0.09, 0.025, 0.20]
    np.testing.assert_allclose(adj, expected, rtol=1e-12)


def test_bh_by_hand_with_nan():
    # sorted p * m / rank: 0.005*5/1=0.025, 0.01*5/2=0.025, 0.03*5/3=0.05, 0.04*5/4=0.05, 0.2*5/5=0.2
    # running min from the top: 0.025, 0.025, 0.05, 0.05, 0.20
    adj = adjust_pvalues(P_WITH_NAN, "bh")
    np.testing.assert_allclose(adj, [0.025, np.nan, 0.05, 0.05, 0.025, 0.20], rtol=1e-12)


def test_adjustments_agree_with_statsmodels_on_the_non_nan_subset():
    from statsmodels.stats.multitest import multipletests

    rng = np.random.default_rng(5)
    p = rng.uniform(0, 0.2, 20)
    p[[3, 11]] = np.nan
    ok = ~np.isnan(p)
    holm = adjust_pvalues(p, "holm")
    bh = adjust_pvalues(p, "bh")
    np.testing.assert_allclose(holm[ok], multipletests(p[ok], method="holm")[1], rtol=1e-12)
    np.testing.assert_allclose(bh[ok], multipletests(p[ok], method="fdr_bh")[1], rtol=1e-12)
    assert np.isnan(holm[[3, 11]]).all() and np.isnan(bh[[3, 11]]).all()
    # statsmodels' default is Holm-Sidak, which is not what we report
    assert not np.allclose(holm[ok], multipletests(p[ok])[1])


def test_adjust_edge_cases():
    assert np.isnan(adjust_pvalues([np.nan, np.nan], "holm")).all()
    assert adjust_pvalues([], "bh").size == 0
    np.testing.assert_allclose(adjust_pvalues([0.6, 0.9], "holm"), [1.0, 1.0])
    np.testing.assert_allclose(adjust_pvalues([0.03], "bh"), [0.03])
    with pytest.raises(HopstudyError):
        adjust_pvalues([0.5, 1.5], "holm")
    with pytest.raises(HopstudyError):
        adjust_pvalues([0.5], "bonferroni")
