"""Tests on plain 1-D arrays: the paper's one-way ANOVA, variance F-test then Student/Welch t-test,
a non-inferiority test with its TOST equivalence p, percent savings with a CI, multiple-comparison
adjustment and effect sizes.

Every result is a frozen dataclass. NaNs in the input are dropped and counted (`nan_dropped`).
When no test is possible the numeric fields that cannot be computed are NaN and `note` says why;
`note` is '' for an ordinary result and may also carry a warning beside valid numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from scipy import optimize, special
from scipy import stats as sps

from hopstudy.errors import HopstudyError

NAN = float("nan")


# ---------------------------------------------------------------- input handling and accurate sums


def _clean(values: Any, what: str) -> tuple[np.ndarray, int]:
    """1-D float array without NaNs, and how many NaNs were dropped."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise HopstudyError(f"{what}: values are not numeric ({exc})") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise HopstudyError(f"{what}: expected a 1-D array of values, got shape {arr.shape}")
    nan = np.isnan(arr)
    arr = arr[~nan]
    if np.isinf(arr).any():
        raise HopstudyError(f"{what}: values contain infinity")
    return arr, int(nan.sum())


def _mean(x: np.ndarray) -> float:
    """Mean with one refinement pass, so it is correct to the last bit or two."""
    m = math.fsum(x) / x.size
    return m + math.fsum(x - m) / x.size


def _centred_ss(x: np.ndarray, m: float) -> float:
    """Sum of squared deviations from m, two-pass with the compensation term (never sum(x^2)-n*m^2)."""
    d = x - m
    return math.fsum(d * d) - math.fsum(d) ** 2 / x.size


@dataclass(frozen=True)
class _Summary:
    n: int
    mean: float
    var: float
    sd: float
    se: float


def _summary(x: np.ndarray) -> _Summary:
    n = int(x.size)
    if n == 0:
        return _Summary(0, NAN, NAN, NAN, NAN)
    mean = _mean(x)
    if n < 2:
        return _Summary(n, mean, NAN, NAN, NAN)
    var = max(_centred_ss(x, mean), 0.0) / (n - 1)
    return _Summary(n, mean, var, math.sqrt(var), math.sqrt(var / n))


def _pair(a: Any, b: Any, names: tuple[str, str] = ("a", "b")) -> tuple[np.ndarray, np.ndarray, _Summary, _Summary, int]:
    """Two cleaned samples, their summaries and the NaNs dropped from both."""
    xa, da = _clean(a, names[0])
    xb, db = _clean(b, names[1])
    return xa, xb, _summary(xa), _summary(xb), da + db


def _join(*notes: str) -> str:
    return "; ".join(n for n in notes if n)


class _Row:
    """Mixin: results turn into flat dicts, ready to become table rows."""

    def as_row(self, prefix: str = "") -> dict[str, Any]:
        row: dict[str, Any] = {}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if isinstance(value, _Row):
                row.update(value.as_row(prefix=f"{prefix}{f.name}_"))
            elif isinstance(value, tuple):
                row[prefix + f.name] = list(value)
            else:
                row[prefix + f.name] = value
        return row

    @property
    def ok(self) -> bool:
        """True when the test statistic and p-value exist."""
        p = getattr(self, "pvalue", NAN)
        return p is not None and not math.isnan(p)


# ---------------------------------------------------------------- one-way ANOVA


@dataclass(frozen=True)
class AnovaResult(_Row):
    """One-way ANOVA. `omega_squared_ci_*` bound the population share of variance explained
    (the quantity eta^2 and omega^2 both estimate) by inverting the noncentral F (Steiger 2004)."""

    statistic: float
    pvalue: float
    df_between: int
    df_within: int
    ss_between: float
    ss_within: float
    ms_between: float
    ms_within: float
    r_squared: float
    eta_squared: float
    omega_squared: float
    omega_squared_ci_low: float
    omega_squared_ci_high: float
    confidence: float
    n_total: int
    k_groups: int
    group_n: tuple[int, ...]
    group_means: tuple[float, ...]
    group_sds: tuple[float, ...]
    group_ses: tuple[float, ...]
    nan_dropped: int
    note: str


def _ncf_lambda_ci(f_obs: float, df1: int, df2: int, confidence: float) -> tuple[float, float]:
    """Confidence limits for the noncentrality of an observed F, by inverting the noncentral F cdf."""
    tail = (1.0 - confidence) / 2.0

    def cdf(lam: float) -> float:
        return sps.f.cdf(f_obs, df1, df2) if lam == 0 else sps.ncf.cdf(f_obs, df1, df2, lam)

    def solve(target: float) -> float:
        if cdf(0.0) <= target:
            return 0.0
        hi = max(10.0, f_obs * df1 * 2.0)
        while cdf(hi) > target:
            hi *= 2.0
            if hi > 1e9:
                return math.inf
        return optimize.brentq(lambda lam: cdf(lam) - target, 0.0, hi, xtol=1e-12, rtol=1e-12)

    return solve(1.0 - tail), solve(tail)


def anova_oneway(groups: Sequence[Any] | Mapping[Any, Any], confidence: float = 0.95) -> AnovaResult:
    """One-way ANOVA across groups (a sequence of 1-D array-likes, or a mapping label -> values).

    Sums of squares are centred two-pass sums on data shifted by a common value, so the result is
    as accurate as the float64 input allows (checked on the NIST StRD ANOVA datasets)."""
    items = list(groups.values()) if isinstance(groups, Mapping) else list(groups)
    cleaned = [_clean(g, f"group {i + 1}") for i, g in enumerate(items)]
    arrays = [a for a, _ in cleaned]
    dropped = sum(d for _, d in cleaned)
    k = len(arrays)
    sizes = tuple(int(a.size) for a in arrays)
    n_total = sum(sizes)
    df_b, df_w = max(k - 1, 0), max(n_total - k, 0)

    nonempty = [a for a in arrays if a.size]
    shift = float(np.median(np.concatenate(nonempty))) if nonempty else 0.0
    shifted = [a - shift for a in arrays]
    sums = [_summary(a) for a in shifted]
    means = tuple(s.mean + shift for s in sums)
    sds = tuple(s.sd for s in sums)
    ses = tuple(s.se for s in sums)

    def degenerate(why: str, **known: float) -> AnovaResult:
        values = dict.fromkeys(
            ("statistic", "pvalue", "ss_between", "ss_within", "ms_between", "ms_within", "r_squared",
             "eta_squared", "omega_squared", "omega_squared_ci_low", "omega_squared_ci_high"), NAN)
        values.update(known)
        return AnovaResult(df_between=df_b, df_within=df_w, confidence=confidence, n_total=n_total,
                           k_groups=k, group_n=sizes, group_means=means, group_sds=sds, group_ses=ses,
                           nan_dropped=dropped, note=_join(why, _dropped_note(dropped)), **values)

    if k < 2:
        return degenerate(f"need at least 2 groups, got {k}")
    empty = [i + 1 for i, n in enumerate(sizes) if n == 0]
    if empty:
        return degenerate(f"group(s) {empty} have no values")
    if df_w < 1:
        return degenerate("no within-group degrees of freedom (every group has a single value)")

    all_shifted = np.concatenate(shifted)
    grand = _mean(all_shifted)
    dev = [s.mean - grand for s in sums]
    weighted = math.fsum(n * d for n, d in zip(sizes, dev))
    ss_b = math.fsum(n * d * d for n, d in zip(sizes, dev)) - weighted**2 / n_total
    ss_b = max(ss_b, 0.0)
    ss_w = math.fsum(_centred_ss(a, s.mean) for a, s in zip(shifted, sums) if a.size > 1)
    ss_w = max(ss_w, 0.0)
    ms_b, ms_w = ss_b / df_b, ss_w / df_w
    ss_t = ss_b + ss_w
    if ss_t == 0.0:
        return degenerate("all values are equal; F is undefined", ss_between=0.0, ss_within=0.0,
                          ms_between=0.0, ms_within=0.0)
    if ss_w == 0.0:
        return degenerate("every group has zero within-group variance; F is undefined",
                          ss_between=ss_b, ss_within=0.0, ms_between=ms_b, ms_within=0.0,
                          r_squared=1.0, eta_squared=1.0)
    f_stat = ms_b / ms_w
    r2 = ss_b / ss_t
    omega = (ss_b - df_b * ms_w) / (ss_t + ms_w)
    lam_lo, lam_hi = _ncf_lambda_ci(f_stat, df_b, df_w, confidence)
    singles = [i + 1 for i, n in enumerate(sizes) if n == 1]
    note = f"group(s) {singles} have a single value" if singles else ""
    return AnovaResult(
        statistic=f_stat, pvalue=float(sps.f.sf(f_stat, df_b, df_w)), df_between=df_b, df_within=df_w,
        ss_between=ss_b, ss_within=ss_w, ms_between=ms_b, ms_within=ms_w, r_squared=r2,
        eta_squared=r2, omega_squared=omega,
        omega_squared_ci_low=lam_lo / (lam_lo + n_total), omega_squared_ci_high=lam_hi / (lam_hi + n_total),
        confidence=confidence, n_total=n_total, k_groups=k, group_n=sizes, group_means=means,
        group_sds=sds, group_ses=ses, nan_dropped=dropped, note=_join(note, _dropped_note(dropped)))


def _dropped_note(dropped: int) -> str:
    return f"{dropped} NaN value(s) dropped" if dropped else ""


# ---------------------------------------------------------------- variance-ratio F-test


@dataclass(frozen=True)
class VarianceFTestResult(_Row):
    """Two-sided variance-ratio F-test, F = s_a^2 / s_b^2 (ddof 1), p = 2*min(cdf, sf) capped at 1."""

    statistic: float
    pvalue: float
    df_num: int
    df_den: int
    var_a: float
    var_b: float
    nan_dropped: int
    note: str


def _f_test_core(sa: _Summary, sb: _Summary) -> tuple[float, float, str]:
    """(statistic, pvalue, reason) of the variance-ratio test; reason is '' for an ordinary test."""
    if sa.n < 2 or sb.n < 2:
        return NAN, NAN, f"need at least 2 values per group (n_a={sa.n}, n_b={sb.n})"
    if sa.var == 0.0 and sb.var == 0.0:
        why = "all values are equal" if sa.mean == sb.mean else "both groups have zero variance"
        return NAN, NAN, f"{why}; the variance ratio is undefined"
    if sb.var == 0.0:
        return math.inf, 0.0, "group b has zero variance: variances differ"
    if sa.var == 0.0:
        return 0.0, 0.0, "group a has zero variance: variances differ"
    stat = sa.var / sb.var
    df_num, df_den = sa.n - 1, sb.n - 1
    p = 2.0 * min(sps.f.cdf(stat, df_num, df_den), sps.f.sf(stat, df_num, df_den))
    return stat, min(float(p), 1.0), ""


def _f_test(sa: _Summary, sb: _Summary, dropped: int) -> VarianceFTestResult:
    stat, p, why = _f_test_core(sa, sb)
    return VarianceFTestResult(stat, p, max(sa.n - 1, 0), max(sb.n - 1, 0), sa.var, sb.var, dropped,
                               _join(why, _dropped_note(dropped)))


def variance_f_test(a: Any, b: Any) -> VarianceFTestResult:
    """The paper's equal-variance pre-test (section 3.1): two-sided F-test of var(a) = var(b)."""
    xa, da = _clean(a, "a")
    xb, db = _clean(b, "b")
    return _f_test(_summary(xa), _summary(xb), da + db)


# ---------------------------------------------------------------- effect sizes


@dataclass(frozen=True)
class EffectSize(_Row):
    """A standardised effect with its confidence interval; `method` names how the CI was made."""

    estimate: float
    ci_low: float
    ci_high: float
    confidence: float
    method: str
    note: str


def _hedges_j(df: float) -> float:
    """Exact small-sample bias correction J(df) = Gamma(df/2) / (sqrt(df/2) Gamma((df-1)/2))."""
    return math.exp(special.gammaln(df / 2) - special.gammaln((df - 1) / 2)) / math.sqrt(df / 2)


def _nct_ncp_ci(t_obs: float, df: float, confidence: float) -> tuple[float, float]:
    """Limits for the noncentrality of an observed t, inverting the noncentral t cdf.

    Solved for |t| and mirrored, since scipy's nct.cdf is unreliable far in the left tail; a NaN from
    it deep in a tail is read as that tail's limit (0 above the observed t, 1 below)."""
    if t_obs < 0:
        lo, hi = _nct_ncp_ci(-t_obs, df, confidence)
        return -hi, -lo
    tail = (1.0 - confidence) / 2.0

    def solve(target: float) -> float:
        def f(ncp: float) -> float:
            c = sps.nct.cdf(t_obs, df, ncp)
            if math.isnan(c):
                c = 0.0 if ncp > t_obs else 1.0
            return c - target

        width = 4.0 + abs(t_obs) / 2.0
        lo, hi = t_obs - width, t_obs + width
        while f(lo) < 0:
            lo -= width
        while f(hi) > 0:
            hi += width
        return optimize.brentq(f, lo, hi, xtol=1e-12, rtol=1e-12)

    return solve(1.0 - tail), solve(tail)


def _d_with_ci(sa: _Summary, sb: _Summary, confidence: float, correct: bool) -> EffectSize:
    name = "hedges_g" if correct else "cohens_d"
    method = "noncentral t inversion (Steiger & Fouladi), pooled SD"
    if sa.n < 2 or sb.n < 2:
        return EffectSize(NAN, NAN, NAN, confidence, method,
                          f"{name}: need at least 2 values per group (n_a={sa.n}, n_b={sb.n})")
    df = sa.n + sb.n - 2
    pooled_var = ((sa.n - 1) * sa.var + (sb.n - 1) * sb.var) / df
    if pooled_var == 0.0:
        return EffectSize(NAN, NAN, NAN, confidence, method,
                          f"{name}: both groups have zero variance; standardised difference undefined")
    d = (sa.mean - sb.mean) / math.sqrt(pooled_var)
    scale = math.sqrt(sa.n * sb.n / (sa.n + sb.n))
    ncp_lo, ncp_hi = _nct_ncp_ci(d * scale, df, confidence)
    j = _hedges_j(df) if correct else 1.0
    return EffectSize(j * d, j * ncp_lo / scale, j * ncp_hi / scale, confidence, method, "")


def cohens_d(a: Any, b: Any, confidence: float = 0.95) -> EffectSize:
    """Cohen's d = (mean_a - mean_b) / pooled SD (ddof 1), CI by noncentral t inversion."""
    return _d_with_ci(_summary(_clean(a, "a")[0]), _summary(_clean(b, "b")[0]), confidence, False)


def hedges_g(a: Any, b: Any, confidence: float = 0.95) -> EffectSize:
    """Hedges' g = J(df) * d with the exact gamma-function J; the CI is the noncentral-t CI of d
    scaled by the same J."""
    return _d_with_ci(_summary(_clean(a, "a")[0]), _summary(_clean(b, "b")[0]), confidence, True)


def eta_squared(groups: Sequence[Any] | Mapping[Any, Any], confidence: float = 0.95) -> EffectSize:
    """Eta squared SS_between / SS_total of a one-way layout, CI by noncentral F inversion."""
    res = anova_oneway(groups, confidence)
    return EffectSize(res.eta_squared, res.omega_squared_ci_low, res.omega_squared_ci_high, confidence,
                      "noncentral F inversion (Steiger 2004)", res.note)


def omega_squared(groups: Sequence[Any] | Mapping[Any, Any], confidence: float = 0.95) -> EffectSize:
    """Omega squared (SS_b - df_b MS_w) / (SS_t + MS_w), less biased than eta squared; same CI."""
    res = anova_oneway(groups, confidence)
    return EffectSize(res.omega_squared, res.omega_squared_ci_low, res.omega_squared_ci_high, confidence,
                      "noncentral F inversion (Steiger 2004)", res.note)


# ---------------------------------------------------------------- two-sample comparison


@dataclass(frozen=True)
class CompareResult(_Row):
    """The paper's two-sample procedure: F-test, then Student's t if equal variances are not rejected
    at alpha, else Welch's. Both t-tests are always reported; `test` names the branch that ran
    (None when no test was possible). Differences are a - b."""

    f_test: VarianceFTestResult
    test: str | None
    statistic: float
    pvalue: float
    df: float
    student_statistic: float
    student_pvalue: float
    student_df: float
    welch_statistic: float
    welch_pvalue: float
    welch_df: float
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    sd_a: float
    sd_b: float
    se_a: float
    se_b: float
    mean_diff: float
    mean_diff_ci_low: float
    mean_diff_ci_high: float
    cohens_d: float
    hedges_g: float
    hedges_g_ci_low: float
    hedges_g_ci_high: float
    alpha: float
    nan_dropped: int
    note: str


def _t_two_sided(t: float, df: float) -> float:
    return float(2.0 * sps.t.sf(abs(t), df))


PROCEDURES = ("f_test_then_t", "student", "welch")


def _student_chosen(f_test_p: float, alpha: float, procedure: str) -> bool:
    """Pooled variance (Student) rather than Welch's, by `procedure`: the paper's F-test at alpha, or the
    protocol's fixed choice; one rule for every two-sample test of a comparison."""
    return f_test_p >= alpha if procedure == "f_test_then_t" else procedure == "student"


def compare_two(a: Any, b: Any, alpha: float = 0.05, procedure: str = "f_test_then_t") -> CompareResult:
    """Compare a with b as the paper does (section 3.1), with Welch's test and Hedges' g beside it.
    `procedure` picks the test reported as `test`/`statistic`/`pvalue`/`df`: the paper's F-test then
    Student or Welch (default), or always Student, or always Welch (a protocol's declared choice); both
    t-tests are always computed. The mean-difference CI (level 1 - alpha) is that of the test reported."""
    if procedure not in PROCEDURES:
        raise HopstudyError(f"compare_two: unknown procedure {procedure!r} (one of {', '.join(PROCEDURES)})")
    _, _, sa, sb, dropped = _pair(a, b)
    ftest = _f_test(sa, sb, dropped)
    f_why = _f_test_core(sa, sb)[2]
    diff = sa.mean - sb.mean if sa.n and sb.n else NAN
    effect = _d_with_ci(sa, sb, 1.0 - alpha, correct=True)
    d = _d_with_ci(sa, sb, 1.0 - alpha, correct=False).estimate if not effect.note else NAN

    base: dict[str, Any] = {
        "f_test": ftest, "n_a": sa.n, "n_b": sb.n, "mean_a": sa.mean, "mean_b": sb.mean, "sd_a": sa.sd,
        "sd_b": sb.sd, "se_a": sa.se, "se_b": sb.se, "mean_diff": diff, "cohens_d": d,
        "hedges_g": effect.estimate, "hedges_g_ci_low": effect.ci_low, "hedges_g_ci_high": effect.ci_high,
        "alpha": alpha, "nan_dropped": dropped}
    if math.isnan(ftest.pvalue):
        return CompareResult(test=None, statistic=NAN, pvalue=NAN, df=NAN, student_statistic=NAN,
                             student_pvalue=NAN, student_df=NAN, welch_statistic=NAN, welch_pvalue=NAN,
                             welch_df=NAN, mean_diff_ci_low=NAN, mean_diff_ci_high=NAN,
                             note=_join(f"no t-test possible: {f_why}", _dropped_note(dropped)), **base)

    df_s = sa.n + sb.n - 2
    pooled = ((sa.n - 1) * sa.var + (sb.n - 1) * sb.var) / df_s
    se_s = math.sqrt(pooled * (1.0 / sa.n + 1.0 / sb.n))
    t_s = diff / se_s
    va, vb = sa.var / sa.n, sb.var / sb.n
    se_w = math.sqrt(va + vb)
    t_w = diff / se_w
    df_w = (va + vb) ** 2 / (va**2 / (sa.n - 1) + vb**2 / (sb.n - 1))
    p_s, p_w = _t_two_sided(t_s, df_s), _t_two_sided(t_w, df_w)
    student = _student_chosen(ftest.pvalue, alpha, procedure)
    t, p, df, se = (t_s, p_s, float(df_s), se_s) if student else (t_w, p_w, df_w, se_w)
    half = float(sps.t.ppf(1.0 - alpha / 2.0, df)) * se
    return CompareResult(test="student" if student else "welch", statistic=t, pvalue=p, df=df,
                         student_statistic=t_s, student_pvalue=p_s, student_df=float(df_s),
                         welch_statistic=t_w, welch_pvalue=p_w, welch_df=df_w,
                         mean_diff_ci_low=diff - half, mean_diff_ci_high=diff + half,
                         note=_join(f_why, effect.note, _dropped_note(dropped)), **base)


# ---------------------------------------------------------------- non-inferiority


@dataclass(frozen=True)
class NonInferiorityResult(_Row):
    """One-sided non-inferiority t-test of H0: mean(a) - mean(b) <= -margin against H1: > -margin,
    with the TOST equivalence p on [-margin, +margin] beside it (both statsmodels' tests).

    `usevar` is the variance the t-tests use: 'pooled' (Student) or 'unequal' (Welch), chosen by
    `procedure` exactly as `compare_two` chooses its test, so both tests of one comparison agree.
    `mean_diff_ci_low` is the one-sided (1 - alpha) lower confidence bound of mean(a) - mean(b):
    a is non-inferior exactly when it lies above -margin. `noninferior` is pvalue < alpha, or None
    when no test was possible (`note` says why)."""

    statistic: float
    pvalue: float
    df: float
    margin: float
    alpha: float
    noninferior: bool | None
    equivalence_pvalue: float
    mean_diff: float
    mean_diff_ci_low: float
    usevar: str | None
    n_a: int
    n_b: int
    nan_dropped: int
    note: str


def noninferiority(a: Any, b: Any, margin: float, alpha: float = 0.05,
                   procedure: str = "f_test_then_t") -> NonInferiorityResult:
    """Is a no worse than b by more than `margin` (same unit, > 0)? statsmodels' one-sided
    `ttest_ind(a, b, alternative='larger', value=-margin)` gives the p-value and `ttost_ind(a, b,
    -margin, margin)` the equivalence p. `procedure` as in `compare_two`: the paper's F-test at alpha
    picks pooled or Welch variance (default), or always 'student' (pooled), or always 'welch'."""
    if procedure not in PROCEDURES:
        raise HopstudyError(f"noninferiority: unknown procedure {procedure!r} (one of {', '.join(PROCEDURES)})")
    try:
        m = float(margin)
    except (TypeError, ValueError):
        m = NAN
    if isinstance(margin, bool) or not (math.isfinite(m) and m > 0):
        raise HopstudyError(f"noninferiority: margin must be a positive number, got {margin!r}")
    if not 0.0 < alpha < 1.0:
        raise HopstudyError(f"noninferiority: alpha must be between 0 and 1, got {alpha}")
    xa, xb, sa, sb, dropped = _pair(a, b)
    diff = sa.mean - sb.mean if sa.n and sb.n else NAN

    def result(why: str, usevar: str | None = None, t: float = NAN, p: float = NAN, df: float = NAN,
               p_eq: float = NAN, low: float = NAN) -> NonInferiorityResult:
        verdict = None if math.isnan(p) else bool(p < alpha)
        return NonInferiorityResult(t, p, df, m, alpha, verdict, p_eq, diff, low, usevar, sa.n,
                                    sb.n, dropped, _join(why, _dropped_note(dropped)))

    if sa.n < 2 or sb.n < 2:
        return result(f"no non-inferiority test possible: need at least 2 values per group (n_a={sa.n}, "
                      f"n_b={sb.n})")
    if sa.var == 0.0 and sb.var == 0.0:
        return result("no non-inferiority test possible: both groups have zero variance")
    usevar = "pooled" if _student_chosen(_f_test_core(sa, sb)[1], alpha, procedure) else "unequal"

    from statsmodels.stats.weightstats import CompareMeans, DescrStatsW, ttest_ind, ttost_ind

    t, p, df = ttest_ind(xa, xb, alternative="larger", usevar=usevar, value=-m)
    p_eq = ttost_ind(xa, xb, -m, m, usevar=usevar)[0]
    low = CompareMeans(DescrStatsW(xa), DescrStatsW(xb)).tconfint_diff(alpha=alpha, alternative="larger",
                                                                         usevar=usevar)[0]
    return result("", usevar, float(t), float(p), float(df), float(p_eq), float(low))


# ---------------------------------------------------------------- percent savings


@dataclass(frozen=True)
class SavingsResult(_Row):
    """Percent savings 100 * (mean_ce - mean_ad) / mean_ce with a CI by `method`.
    `g` is Fieller's z^2 vC / mC^2 (the CI is bounded only when g < 1); `se_pct` is the delta-method
    standard error; `seed` and `n_boot` are recorded for the bootstrap."""

    savings_pct: float
    ci_low_pct: float
    ci_high_pct: float
    method: str
    confidence: float
    n_ce: int
    n_ad: int
    mean_ce: float
    mean_ad: float
    se_pct: float
    g: float
    seed: int | None
    n_boot: int | None
    nan_dropped: int
    note: str


def percent_savings(ce: Any, ad: Any, method: str = "fieller", confidence: float = 0.95,
                    seed: int = 0, n_boot: int = 10000) -> SavingsResult:
    """Savings of AD relative to CE (paper Table 4) with a CI, per statistics.md:
    S = 1 - mA/mC, vX = s_X^2/n_X, z = norm.ppf((1+confidence)/2).
    delta: S -/+ z*sqrt(vA/mC^2 + mA^2 vC/mC^4); fieller: roots of
    (mC^2 - z^2 vC) r^2 - 2 mA mC r + (mA^2 - z^2 vA) = 0 give [1 - r_hi, 1 - r_lo];
    bootstrap: CE and AD resampled independently, percentile interval, seeded."""
    if method not in ("fieller", "delta", "bootstrap"):
        raise HopstudyError(f"percent_savings: unknown method {method!r} (fieller, delta or bootstrap)")
    if not 0.0 < confidence < 1.0:
        raise HopstudyError(f"percent_savings: confidence must be between 0 and 1, got {confidence}")
    xc, xa, sc, sa, dropped = _pair(ce, ad, ("ce", "ad"))
    boot_seed, boot_n = (seed, n_boot) if method == "bootstrap" else (None, None)
    z = float(sps.norm.ppf(0.5 + confidence / 2.0))

    def res(s: float, lo: float, hi: float, se: float, g: float, why: str) -> SavingsResult:
        return SavingsResult(100.0 * s, 100.0 * lo, 100.0 * hi, method, confidence, sc.n, sa.n, sc.mean,
                             sa.mean, 100.0 * se, g, boot_seed, boot_n, dropped,
                             _join(why, _dropped_note(dropped)))

    if sc.n < 2 or sa.n < 2:
        s = 1.0 - sa.mean / sc.mean if sc.n and sa.n and sc.mean != 0 else NAN
        return res(s, NAN, NAN, NAN, NAN, f"need at least 2 values per group for a CI (n_ce={sc.n}, "
                   f"n_ad={sa.n})")
    if sc.mean == 0.0:
        return res(NAN, NAN, NAN, NAN, NAN, "mean CE is zero; savings undefined")
    mc, ma = sc.mean, sa.mean
    vc, va = sc.var / sc.n, sa.var / sa.n
    s = 1.0 - ma / mc
    se = math.sqrt(va / mc**2 + ma**2 * vc / mc**4)
    g = z * z * vc / mc**2
    zero = "both groups have zero variance; the CI has zero width" if vc == 0.0 and va == 0.0 else ""

    if method == "delta":
        return res(s, s - z * se, s + z * se, se, g, zero)
    if method == "fieller":
        if g >= 1.0:
            return res(s, NAN, NAN, se, g, f"Fieller interval unbounded: g = z^2 vC/mC^2 = {g:.3g} >= 1 "
                       "(mean CE not distinguishable from zero at this confidence); no finite CI")
        quad_a = mc * mc - z * z * vc
        disc = (ma * mc) ** 2 - quad_a * (ma * ma - z * z * va)
        root = math.sqrt(max(disc, 0.0))
        r_lo, r_hi = (ma * mc - root) / quad_a, (ma * mc + root) / quad_a
        return res(s, 1.0 - r_hi, 1.0 - r_lo, se, g, zero)

    rng = np.random.default_rng(seed)
    boot_c = xc[rng.integers(0, sc.n, size=(n_boot, sc.n))].mean(axis=1)
    boot_a = xa[rng.integers(0, sa.n, size=(n_boot, sa.n))].mean(axis=1)
    ok = boot_c != 0.0
    boot_s = 1.0 - boot_a[ok] / boot_c[ok]
    tail = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(boot_s, [tail, 1.0 - tail])
    skipped = f"{int((~ok).sum())} bootstrap sample(s) with zero CE mean skipped" if not ok.all() else ""
    return res(s, float(lo), float(hi), se, g, _join(zero, skipped))


# ---------------------------------------------------------------- multiple comparisons


def adjust_pvalues(pvalues: Any, method: str = "holm") -> np.ndarray:
    """Holm (step-down FWER) or Benjamini-Hochberg (step-up FDR) adjusted p-values in input order.
    NaNs stay NaN and do not count as tests (m is the number of non-NaN p-values)."""
    if method not in ("holm", "bh"):
        raise HopstudyError(f"adjust_pvalues: unknown method {method!r} (holm or bh)")
    p = np.asarray(pvalues, dtype=float)
    if p.ndim != 1:
        raise HopstudyError(f"adjust_pvalues: expected a 1-D array of p-values, got shape {p.shape}")
    out = np.full(p.shape, np.nan)
    valid = ~np.isnan(p)
    pv = p[valid]
    if ((pv < 0) | (pv > 1)).any():
        raise HopstudyError("adjust_pvalues: p-values must lie in [0, 1]")
    m = pv.size
    if m == 0:
        return out
    order = np.argsort(pv, kind="stable")
    ranked = pv[order]
    if method == "holm":
        adj = np.maximum.accumulate((m - np.arange(m)) * ranked)
    else:
        adj = np.minimum.accumulate((m / np.arange(1, m + 1) * ranked)[::-1])[::-1]
    unsorted = np.empty(m)
    unsorted[order] = np.minimum(adj, 1.0)
    out[valid] = unsorted
    return out


def as_dict(result: Any) -> dict[str, Any]:
    """A result as a nested dict (dataclasses.asdict); use `result.as_row()` for a flat table row."""
    return asdict(result)
