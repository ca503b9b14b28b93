"""Models of the whole design, beyond the paper: a factorial OLS ANOVA (foot x stiffness x controller),
a mixed model with a random intercept per day, and power / sample size for the next study.

statsmodels is imported inside the functions: it is slow to import and only these need it.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps

from hopstudy.errors import HopstudyError
from hopstudy.stats.core import _Row

NAN = float("nan")
DESIGN_FACTORS = ("foot_radius_m", "extension_stiffness_n_per_m", "controller")


def _design_frame(df: pd.DataFrame, response: str, columns: Sequence[str]) -> tuple[pd.DataFrame, int]:
    """The needed columns with rows lacking the response dropped, and how many were dropped."""
    missing = [c for c in (response, *columns) if c not in df.columns]
    if missing:
        raise HopstudyError(f"design data: missing column(s) {missing}")
    data = df[[response, *columns]].copy()
    data[response] = pd.to_numeric(data[response], errors="coerce")
    keep = data.notna().all(axis=1)
    data = data[keep].reset_index(drop=True)
    if "controller" in columns and (data["controller"] == "CE").any():
        levels = ["CE", *sorted(set(data["controller"]) - {"CE"})]
        data["controller"] = pd.Categorical(data["controller"], categories=levels)
    return data, int((~keep).sum())


def _term_name(raw: str) -> str:
    return re.sub(r"C\((\w+)(?:,\s*Sum)?\)", r"\1", raw)


def _fixed_formula(response: str, factors: Sequence[str], sum_contrasts: bool = False) -> str:
    code = "C({}, Sum)" if sum_contrasts else "C({})"
    return f"{response} ~ " + " * ".join(code.format(f) for f in factors)


def _usable_factors(data: pd.DataFrame, factors: Sequence[str]) -> tuple[list[str], str]:
    single = [f for f in factors if data[f].nunique() < 2]
    note = f"factor(s) {single} have a single level and were left out" if single else ""
    return [f for f in factors if f not in single], note


# ---------------------------------------------------------------- OLS ANOVA of the whole design


def whole_design_anova(df: pd.DataFrame, response: str = "joules_per_jump",
                       factors: Sequence[str] = DESIGN_FACTORS, typ: int = 2) -> pd.DataFrame:
    """Type II (default) or III ANOVA of response ~ foot x stiffness x controller by OLS with
    categorical factors (type III uses sum-to-zero contrasts, as it must).

    One row per term plus 'Residual': term, sum_sq, df, F, p_value, partial_eta_squared
    (SS_term / (SS_term + SS_residual)), n_obs, anova_type, response, note. The note names empty
    cells, a rank-deficient design, dropped rows or single-level factors."""
    import statsmodels.formula.api as smf
    from statsmodels.stats.anova import anova_lm
    from statsmodels.tools import sm_exceptions

    if typ not in (2, 3):
        raise HopstudyError(f"whole_design_anova: typ must be 2 or 3, got {typ}")
    data, dropped = _design_frame(df, response, factors)
    used, note_single = _usable_factors(data, factors)
    notes = [note_single, f"{dropped} row(s) without a response dropped" if dropped else ""]
    columns = ["term", "sum_sq", "df", "F", "p_value", "partial_eta_squared", "n_obs", "anova_type",
               "response", "note"]
    if not used:
        why = "; ".join(n for n in notes + ["no factor has two levels; nothing to test"] if n)
        return pd.DataFrame([{"term": "Residual", "sum_sq": NAN, "df": NAN, "F": NAN, "p_value": NAN,
                              "partial_eta_squared": NAN, "n_obs": len(data), "anova_type": typ,
                              "response": response, "note": why}], columns=columns)
    cells = data.groupby(list(used), observed=True).size()
    n_cells = math.prod(data[f].nunique() for f in used)
    if len(cells) < n_cells:
        notes.append(f"{n_cells - len(cells)} of {n_cells} design cells are empty; some interactions are "
                     "not estimable")
    with warnings.catch_warnings():
        # a rank-deficient design is reported in the note instead
        for category in (RuntimeWarning, sm_exceptions.ValueWarning,
                         getattr(sm_exceptions, "SingularMatrixWarning", RuntimeWarning)):
            warnings.simplefilter("ignore", category)
        model = smf.ols(_fixed_formula(response, used, sum_contrasts=typ == 3), data=data).fit()
        table = anova_lm(model, typ=typ)
    if model.df_resid < 1:
        notes.append("no residual degrees of freedom; F-tests impossible")
    rank = int(np.linalg.matrix_rank(model.model.exog))
    if rank < model.model.exog.shape[1]:
        notes.append(f"design matrix rank {rank} < {model.model.exog.shape[1]} columns")
    table = table.drop(index=[i for i in table.index if i == "Intercept"])
    ss_resid = float(table.loc["Residual", "sum_sq"])
    note = "; ".join(n for n in notes if n)
    rows = []
    for raw, rec in table.iterrows():
        is_resid = raw == "Residual"
        ss = float(rec["sum_sq"])
        rows.append({
            "term": "Residual" if is_resid else _term_name(str(raw)),
            "sum_sq": ss, "df": float(rec["df"]),
            "F": NAN if is_resid else float(rec["F"]),
            "p_value": NAN if is_resid else float(rec["PR(>F)"]),
            "partial_eta_squared": NAN if is_resid or ss + ss_resid == 0 else ss / (ss + ss_resid),
            "n_obs": len(data), "anova_type": typ, "response": response,
            "note": note or ("residual row: no test" if is_resid else ""),
        })
    return pd.DataFrame(rows, columns=columns)


# ---------------------------------------------------------------- mixed model, random intercept per day


@dataclass(frozen=True)
class MixedModelResult(_Row):
    """MixedLM fit of response ~ foot x stiffness x controller + (1 | day).

    fixed_effects: term, estimate, std_error, z, p_value, ci_low, ci_high, ols_estimate.
    day_variance is the random-intercept variance; boundary is True when it is (near) zero, in which
    case the mixed model is the OLS model and `max_abs_diff_vs_ols` shows it. lrt_* test
    day_variance = 0 by ML likelihood ratio against OLS, p from the 50:50 chi2(0)/chi2(1) mixture."""

    fixed_effects: pd.DataFrame
    day_variance: float
    residual_variance: float
    day_share: float
    n_obs: int
    n_days: int
    converged: bool
    boundary: bool
    lrt_statistic: float
    lrt_pvalue: float
    max_abs_diff_vs_ols: float
    formula: str
    warnings: tuple[str, ...]
    note: str

    @property
    def ok(self) -> bool:
        return not self.fixed_effects.empty

    def to_frame(self) -> pd.DataFrame:
        """One row per fixed effect with the model-level figures repeated on each (warnings joined by
        '; '); a single row with term None when the fit failed, so the note is never lost."""
        frame = self.fixed_effects.copy() if self.ok else pd.DataFrame({"term": [None]})
        for name in ("day_variance", "residual_variance", "day_share", "n_obs", "n_days", "converged",
                     "boundary", "lrt_statistic", "lrt_pvalue", "max_abs_diff_vs_ols", "formula"):
            frame[name] = getattr(self, name)
        frame["warnings"] = "; ".join(self.warnings)
        frame["note"] = self.note
        return frame


def mixed_model_day(df: pd.DataFrame, response: str = "joules_per_jump", day: str = "date",
                    factors: Sequence[str] = DESIGN_FACTORS, reml: bool = True,
                    boundary_tol: float = 1e-4) -> MixedModelResult:
    """Random intercept per day (battery, oil, bed vary by day). REML by default.

    MixedLM's known pitfall: when the day variance is near zero the optimum is on the boundary, the
    Hessian can be singular and the fit may report non-convergence. "At the boundary" means the day
    variance estimate is zero, the edge of its allowed range (boundary=True when day_variance <=
    boundary_tol * residual_variance): the note then says the model reduces to OLS and how far the
    fixed effects are from OLS. statsmodels' own boundary warning alone does not set it (it also fires
    for a non-positive-definite Hessian with a clearly positive day variance); the note says which fit
    warned and what the estimate is."""
    import statsmodels.formula.api as smf

    data, dropped = _design_frame(df, response, (*factors, day))
    used, note_single = _usable_factors(data, factors)
    notes = [note_single, f"{dropped} row(s) with missing values dropped" if dropped else ""]
    formula = _fixed_formula(response, used) if used else f"{response} ~ 1"
    n_days = int(data[day].nunique())
    empty = pd.DataFrame(columns=["term", "estimate", "std_error", "z", "p_value", "ci_low", "ci_high",
                                  "ols_estimate"])

    def failed(why: str) -> MixedModelResult:
        return MixedModelResult(empty, NAN, NAN, NAN, len(data), n_days, False, False, NAN, NAN, NAN,
                                formula, (), "; ".join(n for n in [why, *notes] if n))

    if n_days < 2:
        return failed(f"need at least 2 days for a day variance, got {n_days}")
    ols = smf.ols(formula, data=data).fit()
    if ols.df_resid <= n_days - 1:
        return failed("too few observations beyond the fixed effects to separate day and residual variance")

    caught: list[str] = []
    warned_boundary: dict[bool, bool] = {}

    def fit(use_reml: bool) -> Any:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            model = smf.mixedlm(formula, data=data, groups=data[day])
            result = model.fit(reml=use_reml)
        messages = [str(w.message).splitlines()[0] for w in seen]
        caught.extend(messages)
        warned_boundary[use_reml] = any("boundary" in m.lower() for m in messages)
        return result

    try:
        res = fit(reml)
        res_ml = res if not reml else fit(False)
    except (np.linalg.LinAlgError, ValueError) as exc:
        return failed(f"mixed model fit failed: {exc}")

    day_var = max(float(res.cov_re.iloc[0, 0]), 0.0)
    resid_var = float(res.scale)
    boundary = day_var <= boundary_tol * resid_var
    fit_name = "REML" if reml else "ML"
    if not boundary and warned_boundary.get(reml):
        notes.insert(0, f"statsmodels warned that the {fit_name} fit may be on the boundary, but its day variance"
                        f" estimate {day_var:.3g} is not zero ({100 * day_var / (day_var + resid_var):.0f} % of the"
                        " total variance): the warning comes from an ill-conditioned Hessian, and the standard"
                        " errors of the variances are unreliable")
    if reml and not boundary and float(res_ml.cov_re.iloc[0, 0]) <= boundary_tol * float(res_ml.scale):
        notes.insert(0, "the maximum-likelihood refit used for the likelihood-ratio test puts the day variance at"
                        " zero (ML estimates variances lower than REML), so that test cannot see the day effect")
    fe = res.fe_params
    ci = res.conf_int().loc[fe.index]
    fixed = pd.DataFrame({
        "term": [_term_name(t) for t in fe.index],
        "estimate": fe.to_numpy(),
        "std_error": res.bse_fe.loc[fe.index].to_numpy(),
        "z": res.tvalues.loc[fe.index].to_numpy(),
        "p_value": res.pvalues.loc[fe.index].to_numpy(),
        "ci_low": ci.iloc[:, 0].to_numpy(),
        "ci_high": ci.iloc[:, 1].to_numpy(),
        "ols_estimate": ols.params.loc[fe.index].to_numpy(),
    })
    max_diff = float(np.max(np.abs(fixed["estimate"] - fixed["ols_estimate"])))
    lrt = max(2.0 * (float(res_ml.llf) - float(ols.llf)), 0.0)
    lrt_p = 0.5 * float(sps.chi2.sf(lrt, 1)) if lrt > 0 else 1.0
    if boundary:
        notes.insert(0, f"day variance estimated as zero (the edge of its range; {day_var:.3g} against residual"
                        f" variance {resid_var:.3g}): the mixed model reduces to OLS (fixed effects differ from OLS"
                        f" by at most {max_diff:.3g}); standard errors of the variance are unreliable")
    if not res.converged:
        notes.insert(0, "MixedLM did not report convergence")
    return MixedModelResult(fixed, day_var, resid_var, day_var / (day_var + resid_var), len(data), n_days,
                            bool(res.converged), bool(boundary), lrt, lrt_p, max_diff, formula,
                            tuple(dict.fromkeys(caught)), "; ".join(n for n in notes if n))


# ---------------------------------------------------------------- power and sample size


@dataclass(frozen=True)
class PowerResult(_Row):
    """Power of the two-sided two-sample t-test to detect mean_ce * savings_frac, Welch form:
    noncentral t with ncp = diff / sqrt(sd_ce^2/n_ce + sd_ad^2/n_ad) and Welch-Satterthwaite df."""

    power: float
    n_ce: int
    n_ad: int
    savings_frac: float
    mean_diff: float
    effect_size_d: float
    df: float
    noncentrality: float
    alpha: float
    method: str
    note: str


_POWER_METHOD = "Welch t, noncentral t (Welch-Satterthwaite df)"


def achieved_power(n_ce: int, n_ad: int, ce_sd: float, ad_sd: float, mean_ce: float, savings_frac: float,
                   alpha: float = 0.05) -> PowerResult:
    """Power to detect a savings of savings_frac (0.10 = 10 %) of mean_ce with n_ce and n_ad experiments."""
    diff = mean_ce * savings_frac
    rms_sd = math.sqrt((ce_sd**2 + ad_sd**2) / 2.0) if ce_sd >= 0 and ad_sd >= 0 else NAN
    d = diff / rms_sd if rms_sd and not math.isnan(rms_sd) else NAN

    def res(power: float, df: float, ncp: float, why: str) -> PowerResult:
        return PowerResult(power, n_ce, n_ad, savings_frac, diff, d, df, ncp, alpha, _POWER_METHOD, why)

    bad = [name for name, v in (("ce_sd", ce_sd), ("ad_sd", ad_sd), ("mean_ce", mean_ce),
                                ("savings_frac", savings_frac)) if v is None or not math.isfinite(v)]
    if bad:
        return res(NAN, NAN, NAN, f"{bad} not finite; power undefined")
    if n_ce < 2 or n_ad < 2:
        return res(NAN, NAN, NAN, f"need at least 2 experiments per group (n_ce={n_ce}, n_ad={n_ad})")
    if ce_sd < 0 or ad_sd < 0:
        return res(NAN, NAN, NAN, "standard deviations must be non-negative")
    vc, va = ce_sd**2 / n_ce, ad_sd**2 / n_ad
    if vc + va == 0.0:
        return res(NAN, NAN, NAN, "both standard deviations are zero; power undefined")
    df = (vc + va) ** 2 / (vc**2 / (n_ce - 1) + va**2 / (n_ad - 1))
    ncp = diff / math.sqrt(vc + va)
    crit = float(sps.t.ppf(1.0 - alpha / 2.0, df))
    power = _two_sided_t_power(crit, df, ncp)
    return res(power, df, ncp, "")


def _two_sided_t_power(crit: float, df: float, ncp: float) -> float:
    """P(|T| > crit) for a noncentral t; scipy's tails turn NaN for a large noncentrality, where the
    normal limit of each tail is used instead."""
    a = abs(ncp)
    upper = float(sps.nct.sf(crit, df, a))
    if not math.isfinite(upper):
        upper = float(sps.norm.sf(crit - a))
    lower = float(sps.nct.cdf(-crit, df, a))
    if not math.isfinite(lower):
        lower = float(sps.norm.cdf(-crit - a))
    return min(1.0, upper + lower)


def power_analysis(ce_sd: float, ad_sd: float, mean_ce: float,
                   savings_fracs: Sequence[float] = (0.05, 0.10, 0.15), power: float = 0.8,
                   alpha: float = 0.05, ratio: float = 1.0, max_n: int = 100_000) -> pd.DataFrame:
    """Experiments per condition needed to detect each savings with the given power (two-sided Welch t).

    n_ce is the smallest n with power >= target and n_ad = ceil(ratio * n_ce). One row per savings:
    savings_frac, savings_pct, mean_ce, mean_ad, mean_diff, ce_sd, ad_sd, effect_size_d, n_ce, n_ad,
    achieved_power, target_power, alpha, method, note."""
    if not 0.0 < power < 1.0 or not 0.0 < alpha < 1.0:
        raise HopstudyError(f"power_analysis: power and alpha must lie in (0, 1), got {power}, {alpha}")
    if ratio <= 0:
        raise HopstudyError(f"power_analysis: ratio must be positive, got {ratio}")
    rows = []
    for frac in savings_fracs:
        def at(n: int, frac: float = frac) -> PowerResult:
            return achieved_power(n, max(2, math.ceil(ratio * n)), ce_sd, ad_sd, mean_ce, frac, alpha)

        first = at(2)
        note, best = first.note, None
        if not note and frac == 0:
            note = "savings of zero cannot be detected"
        elif not note:
            hi = 2
            while at(hi).power < power and hi < max_n:
                hi = min(hi * 2, max_n)
            if at(hi).power < power:
                note = f"more than {max_n} experiments per condition needed"
            else:
                lo = max(hi // 2, 2)
                if at(lo).power >= power:
                    hi = lo
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    lo, hi = (lo, mid) if at(mid).power >= power else (mid, hi)
                best = at(hi)
        rows.append({
            "savings_frac": frac, "savings_pct": 100.0 * frac, "mean_ce": mean_ce,
            "mean_ad": mean_ce * (1.0 - frac), "mean_diff": first.mean_diff, "ce_sd": ce_sd, "ad_sd": ad_sd,
            "effect_size_d": first.effect_size_d,
            "n_ce": best.n_ce if best else None, "n_ad": best.n_ad if best else None,
            "achieved_power": best.power if best else NAN, "target_power": power, "alpha": alpha,
            "method": _POWER_METHOD, "note": note,
        })
    frame = pd.DataFrame(rows)
    return frame.astype({"n_ce": "Int64", "n_ad": "Int64"})
