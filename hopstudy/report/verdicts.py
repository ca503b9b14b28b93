"""One verdict per claim of the study, worded by the design and the numbers with their uncertainty.

The claims are the paper's (does active damping save energy; does its coefficient matter; does foot
size matter more than stiffness; does it keep the jump height; does the simulator predict what was
measured), tested on whatever design the protocol has: the counts, levels and cells come from the
protocol's design and the analysis tables, and a claim the design cannot test gets one sentence
saying why. Plain DataFrames in, frozen values out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from hopstudy.report.paper import QUOTES, Quote
from hopstudy.report.tables import finite, p_text

Z95 = 1.959963984540054


@dataclass(frozen=True)
class Design:
    """The factor levels of the study as the protocol declares them (SI units)."""

    feet_m: tuple[float, ...]
    stiffnesses_n_per_m: tuple[float, ...]
    ad_coefficients_kg_per_s: tuple[float, ...]
    has_ce: bool = True
    medium: str = ""

    @classmethod
    def from_conditions(cls, conditions: pd.DataFrame, medium: str = "") -> Design:
        """The design of a `conditions` table (one protocol version)."""
        ad = pd.to_numeric(conditions["ad_coefficient_kg_per_s"], errors="coerce").dropna()
        return cls(tuple(sorted({float(f) for f in conditions["foot_radius_m"]})),
                   tuple(sorted({float(k) for k in conditions["extension_stiffness_n_per_m"]})),
                   tuple(sorted({float(a) for a in ad})), bool((conditions["controller"] == "CE").any()), medium)

    @property
    def cell_noun(self) -> tuple[str, str]:
        """What a cell of the design is called (singular, plural): the factors that vary."""
        nf, nk = len(self.feet_m), len(self.stiffnesses_n_per_m)
        if nf > 1 and nk > 1:
            return "foot x stiffness cell", "foot x stiffness cells"
        if nk > 1:
            return "extension stiffness", "extension stiffnesses"
        if nf > 1:
            return "foot", "feet"
        return "cell", "cells"

    def cells(self, n: int) -> str:
        """'n cells', with the factors held at one level after it in brackets."""
        fixed = ", ".join(p for p in (f"foot {mm(self.feet_m[0])}" if len(self.feet_m) == 1 else "",
                                      f"{self.stiffnesses_n_per_m[0]:.0f} N/m"
                                      if len(self.stiffnesses_n_per_m) == 1 else "") if p)
        return plural(n, *self.cell_noun) + (f" ({fixed})" if fixed else "")

    @property
    def n_cells(self) -> int:
        return len(self.feet_m) * len(self.stiffnesses_n_per_m)

    def cell(self, foot_m: float, stiffness: float) -> str:
        """A foot x stiffness cell named by the factors that vary (a single level is said once, elsewhere)."""
        parts = []
        if len(self.feet_m) > 1:
            parts.append(f"foot {mm(foot_m)}")
        if len(self.stiffnesses_n_per_m) > 1:
            parts.append(f"{stiffness:.0f} N/m")
        return ", ".join(parts) or f"foot {mm(foot_m)}, {stiffness:.0f} N/m"

    def condition(self, foot_m: float, stiffness: float, ad: float | None) -> str:
        base = self.cell(foot_m, stiffness)
        return base if ad is None or not finite(ad) else f"{base}, d_AD {ad:.0f} kg/s"


@dataclass(frozen=True)
class Verdict:
    """A claim, its answer ('yes', 'no', 'partly', 'not shown', 'untestable', 'not computed'), the sentence
    saying it with the numbers, the per-cell evidence and what the paper said about it."""

    key: str
    question: str
    answer: str
    sentence: str
    details: tuple[str, ...] = ()
    paper: Quote | None = None
    testable: bool = True

    @property
    def line(self) -> str:
        return f"{self.question} {self.sentence}"


@dataclass(frozen=True)
class SimulatorInputs:
    """The simulator beside the measurements: per condition (controller, foot, stiffness, measured mean,
    SE, n, raw and calibrated prediction, measured and simulated apex) and per cell (raw and calibrated
    simulated savings)."""

    conditions: pd.DataFrame | None
    cells: pd.DataFrame | None
    mode: str | None = None
    calibrated: bool = False


def mm(foot_m: float) -> str:
    return f"{float(foot_m) * 1000:.0f} mm"


def plural(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else (many or one + 's')}"


def _p(p: float, alpha: float) -> str:
    return "p < 0.001" if p < 0.001 else f"p = {_p_value(p, alpha)}"


def _p_value(p: float, alpha: float) -> str:
    return p_text(p, alpha, short=True)


def _p_span(ps: Sequence[float], alpha: float) -> str:
    ps = sorted(float(p) for p in ps)
    if len(ps) == 1 or _p_value(ps[0], alpha) == _p_value(ps[-1], alpha):
        return _p(ps[0], alpha)
    return f"p from {_p_value(ps[0], alpha)} to {_p_value(ps[-1], alpha)}"


def _levels(values: Sequence[float], fmt: str, unit: str) -> str:
    return ", ".join(format(v, fmt) for v in values) + f" {unit}"


def _ci(lo: float, hi: float, digits: int = 1, unit: str = "") -> str:
    u = f" {unit}" if unit else ""
    return f"95% CI {lo:+.{digits}f} to {hi:+.{digits}f}{u}"


def _rows(df: pd.DataFrame | None, *cols: str) -> pd.DataFrame | None:
    if df is None or df.empty or any(c not in df.columns for c in cols):
        return None
    return df


# ---------------------------------------------------------------- does AD save energy?


def savings_verdict(design: Design, table4: pd.DataFrame | None) -> Verdict:
    """Per foot x stiffness cell, the pooled AD saving against CE with its 95% CI."""
    q = "Does active damping save energy?"
    if not design.has_ce or not design.ad_coefficients_kg_per_s:
        return Verdict("savings", q, "untestable", "The design has no CE control to compare AD against, so the "
                       "saving cannot be measured." if not design.has_ce else
                       "The design has no AD condition, so there is no saving to measure.",
                       paper=QUOTES["table4"], testable=False)
    t4 = _rows(table4, "savings_pct", "ci_low_pct", "ci_high_pct")
    if t4 is None:
        return Verdict("savings", q, "not computed", "No savings computed yet: run `hopstudy analyze`.",
                       paper=QUOTES["table4"])
    t4 = t4.sort_values(["foot_radius_m", "extension_stiffness_n_per_m"])
    details, clear, worse, shown, unbounded = [], 0, 0, 0, 0
    for r in t4.itertuples():
        name = design.cell(r.foot_radius_m, r.extension_stiffness_n_per_m)
        if not finite(r.savings_pct):
            details.append(f"{name}: no saving computed ({getattr(r, 'note', None) or 'too few experiments'}).")
            continue
        shown += 1
        ci = (f" (95% CI {r.ci_low_pct:.1f} to {r.ci_high_pct:.1f} %)" if finite(r.ci_low_pct)
              and finite(r.ci_high_pct) else " (no bounded 95% CI)")
        counts = f"; CE {r.mean_ce:.1f} J (n = {int(r.n_ce)}), AD {r.mean_ad:.1f} J (n = {int(r.n_ad)})" \
            if finite(getattr(r, "mean_ce", None)) and finite(getattr(r, "n_ce", None)) else ""
        details.append(f"{name}: {r.savings_pct:.1f} % saved{ci}{counts}.")
        bounded = finite(r.ci_low_pct) and finite(r.ci_high_pct)
        unbounded += int(not bounded)
        clear += int(bounded and r.ci_low_pct > 0)
        worse += int(bounded and r.ci_high_pct < 0)
    n = len(t4)
    cells = design.cells(n)
    span = _span([r.savings_pct for r in t4.itertuples() if finite(r.savings_pct)], "%")
    includes, missing = shown - clear - worse - unbounded, n - shown
    if shown == 0:
        answer, text = "not computed", f"No saving could be computed in any of the {cells}."
    elif clear == n:
        answer = "yes"
        text = (f"Yes: AD used less energy per jump than CE in {clear} of {cells}, each 95% CI above zero "
                f"(savings {span}).")
    elif clear > 0:
        answer = "partly"
        rest = _unclear_cells(includes + worse, worse > 0, unbounded, missing, alone="the other ")
        text = f"Partly: AD saved energy with a 95% CI above zero in {clear} of {cells}; {rest} (savings {span})."
    elif worse:
        answer = "no"
        rest = _unclear_cells(includes, False, unbounded, missing)
        text = (f"No: AD cost more than CE, 95% CI below zero, in {worse} of {cells}{'; ' + rest if rest else ''} "
                f"(savings {span}).")
    elif includes == n:
        answer = "not shown"
        text = f"Not shown: in each of the {cells} the 95% CI of the saving includes zero (savings {span})."
    else:
        answer = "not shown"
        text = (f"Not shown: in none of the {cells} is the 95% CI of the saving above zero; "
                f"{_unclear_cells(includes, False, unbounded, missing)} (savings {span}).")
    return Verdict("savings", q, answer, text, tuple(details), QUOTES["table4"])


def _unclear_cells(includes: int, below: bool, unbounded: int, missing: int, alone: str = "") -> str:
    """The cells whose saving is not shown, by why: the interval includes zero (or lies below it), there is
    no bounded interval, or no saving at all; `alone` goes before the count when only the first applies."""
    parts = []
    if includes:
        lead = alone if not (unbounded or missing) else ""
        parts.append(f"in {lead}{includes} the interval includes zero{' or lies below it' if below else ''}")
    if unbounded:
        parts.append(f"{unbounded} {'has' if unbounded == 1 else 'have'} no bounded 95% CI")
    if missing:
        parts.append(f"in {missing} no saving could be computed")
    return "; ".join(parts)


def _span(values: Sequence[float], unit: str, digits: int = 1) -> str:
    vals = [float(v) for v in values if finite(v)]
    if not vals:
        return "none"
    lo, hi = min(vals), max(vals)
    return f"{lo:.{digits}f} {unit}" if math.isclose(lo, hi) else f"{lo:.{digits}f} to {hi:.{digits}f} {unit}"


# ---------------------------------------------------------------- does the AD coefficient matter?


def coefficient_verdict(design: Design, table1: pd.DataFrame | None, by_ad: pd.DataFrame | None,
                        alpha: float) -> Verdict:
    """Per cell, the one-way ANOVA of energy across the AD coefficients, and the spread of the savings
    coefficient by coefficient."""
    q = "Does the AD coefficient matter?"
    k = len(design.ad_coefficients_kg_per_s)
    if k < 2:
        level = f" ({design.ad_coefficients_kg_per_s[0]:.0f} kg/s)" if k else ""
        return Verdict("coefficient", q, "untestable",
                       f"The design has {plural(k, 'AD coefficient')}{level}, so whether the coefficient matters "
                       "cannot be tested.", paper=QUOTES["table1"], testable=False)
    t1 = _rows(table1, "p_value")
    if t1 is None:
        return Verdict("coefficient", q, "not computed", "Not computed yet: run `hopstudy analyze`.",
                       paper=QUOTES["table1"])
    t1 = t1.sort_values(["foot_radius_m", "extension_stiffness_n_per_m"])
    tested = t1[t1["p_value"].notna()]
    levels = _levels(design.ad_coefficients_kg_per_s, ".0f", "kg/s")
    details = []
    for r in t1.itertuples():
        name = design.cell(r.foot_radius_m, r.extension_stiffness_n_per_m)
        if not finite(r.p_value):
            details.append(f"{name}: no ANOVA ({getattr(r, 'note', None) or 'too few experiments'}).")
            continue
        eta = f", eta\u00b2 = {r.eta_squared:.2f}" if finite(getattr(r, "eta_squared", None)) else ""
        details.append(f"{name}: F({int(r.df_between)}, {int(r.df_within)}) = {r.f_statistic:.2f}, "
                       f"{_p(r.p_value, alpha)}{eta}.")
    spread = ""
    sba = _rows(by_ad, "savings_pct")
    if sba is not None:
        widths = [float(g["savings_pct"].max() - g["savings_pct"].min())
                  for _, g in sba.groupby(["foot_radius_m", "extension_stiffness_n_per_m"])
                  if g["savings_pct"].notna().sum() >= 2]
        if widths:
            spread = (f"; coefficient by coefficient the savings differ by at most {max(widths):.1f} percentage "
                      f"points within any {design.cell_noun[0]}")
    n = len(t1)
    if tested.empty:
        return Verdict("coefficient", q, "not computed", f"No ANOVA could be computed in any of the "
                       f"{design.cells(n)} (see the notes of Table 1).", tuple(details), QUOTES["table1"])
    below = int((tested["p_value"] < alpha).sum())
    head = f"one-way ANOVA across the {k} AD coefficients ({levels}) in {design.cells(len(tested))}, " \
           f"{_p_span(tested['p_value'], alpha)}"
    if below == 0:
        text = f"No detectable effect: {head}, none below {alpha:g}{spread}."
        answer = "no"
    else:
        held = ""
        if "p_holm" in tested.columns:
            held = f" ({int((tested['p_holm'] < alpha).sum())} after Holm's adjustment)"
        text = f"Yes in {below} of {design.cells(len(tested))}{held}: {head}{spread}."
        answer = "yes" if below == len(tested) else "partly"
    return Verdict("coefficient", q, answer, text, tuple(details), QUOTES["table1"])


# ---------------------------------------------------------------- foot size against stiffness


def _effect(t4: pd.DataFrame, factor: str, other: str, high_first: bool) -> tuple[float, float, int, int] | None:
    """Mean over the other factor's levels of savings(extreme level) - savings(opposite extreme), with its
    SE from the delta-method SEs of the cells, the number of levels it is over and the number of levels;
    a level counts only when both its cells have a saving and an SE. None when no level does."""
    diffs, variances, levels = [], [], 0
    for _, g in t4.groupby(other):
        g = g.sort_values(factor)
        if len(g) < 2:
            continue
        levels += 1
        lo, hi = g.iloc[0], g.iloc[-1]
        if not all(finite(c[k]) for c in (lo, hi) for k in ("savings_pct", "delta_se_pct")):
            continue
        a, b = (hi, lo) if high_first else (lo, hi)
        diffs.append(float(a["savings_pct"] - b["savings_pct"]))
        variances.append(float(a["delta_se_pct"]) ** 2 + float(b["delta_se_pct"]) ** 2)
    if not diffs:
        return None
    return float(np.mean(diffs)), math.sqrt(sum(variances)) / len(diffs), len(diffs), levels


def foot_verdict(design: Design, table4: pd.DataFrame | None) -> Verdict:
    """Whether the savings change more between the smallest and largest foot than between the softest
    and stiffest spring (cell savings, delta-method 95% CIs)."""
    q = "Does foot size matter more than stiffness?"
    nf, nk = len(design.feet_m), len(design.stiffnesses_n_per_m)
    if nf < 2:
        return Verdict("foot", q, "untestable",
                       f"The design has a single foot ({mm(design.feet_m[0])}), so foot size is not a factor "
                       "of this study and cannot be compared with stiffness.", paper=QUOTES["foot"], testable=False)
    if nk < 2:
        return Verdict("foot", q, "untestable",
                       f"The design has a single extension stiffness ({design.stiffnesses_n_per_m[0]:.0f} N/m), "
                       "so the foot-size effect has no stiffness effect to be compared with.",
                       paper=QUOTES["foot"], testable=False)
    t4 = _rows(table4, "savings_pct", "delta_se_pct")
    if t4 is None:
        return Verdict("foot", q, "not computed", "Not computed yet: run `hopstudy analyze`.", paper=QUOTES["foot"])
    foot = _effect(t4, "foot_radius_m", "extension_stiffness_n_per_m", high_first=False)
    stiff = _effect(t4, "extension_stiffness_n_per_m", "foot_radius_m", high_first=True)
    if foot is None or stiff is None:
        return Verdict("foot", q, "not computed", "Too few cells with a saving and its standard error to compare foot size with "
                       "stiffness.",
                       paper=QUOTES["foot"])
    (df, sf, nf_used, nf_levels), (dk, sk, nk_used, nk_levels) = foot, stiff
    small, large = mm(design.feet_m[0]), mm(design.feet_m[-1])
    soft, stiffest = design.stiffnesses_n_per_m[0], design.stiffnesses_n_per_m[-1]
    f_over = f"; over {nf_used} of the {nf_levels} stiffnesses" if nf_used < nf_levels else ""
    k_over = f"; over {nk_used} of the {nk_levels} feet" if nk_used < nk_levels else ""
    f_text = (f"the {small} foot instead of the {large} one changes the saving by {df:+.1f} points "
              f"({_ci(df - Z95 * sf, df + Z95 * sf)}{f_over})")
    k_text = (f"{stiffest:.0f} instead of {soft:.0f} N/m by {dk:+.1f} points "
              f"({_ci(dk - Z95 * sk, dk + Z95 * sk)}{k_over})")
    f_clear, k_clear = abs(df) > Z95 * sf, abs(dk) > Z95 * sk
    gap = abs(df) - abs(dk)
    gap_se = math.hypot(sf, sk)
    if abs(df) > abs(dk):
        lead = "Yes" if f_clear and abs(gap) > Z95 * gap_se else "Foot size changed the savings more, but not clearly"
    else:
        lead = "No" if k_clear and abs(gap) > Z95 * gap_se else "Stiffness changed the savings as much or more, " \
                                                                  "but not clearly"
    answer = {"Yes": "yes", "No": "no"}.get(lead, "not shown")
    why = []
    why.append("the foot effect's interval excludes zero" if f_clear else "the foot effect's interval includes zero")
    why.append("the stiffness effect's excludes zero" if k_clear else "the stiffness effect's includes zero")
    text = f"{lead}: {f_text}; {k_text}; {' and '.join(why)}."
    return Verdict("foot", q, answer, text, paper=QUOTES["foot"])


# ---------------------------------------------------------------- does AD keep the jump height?


def height_verdict(design: Design, heights: pd.DataFrame | None, margin_mm: float | None,
                   alpha: float) -> Verdict:
    """Non-inferiority of AD's apex height against CE's, per AD condition, within the protocol's margin:
    from the analysis's one-sided test (`noninferior`, `noninferiority_p_value`, `equivalence_p_value`)
    when the table has it, else from the lower bound of the difference's 95% CI."""
    q = "Does active damping keep the jump height?"
    h = _rows(heights, "diff_mm")
    if not design.has_ce or not design.ad_coefficients_kg_per_s:
        return Verdict("height", q, "untestable", "The design has no AD-versus-CE pair to compare heights.",
                       paper=QUOTES["heights"], testable=False)
    if h is None:
        return Verdict("height", q, "not computed", "Not computed yet: run `hopstudy analyze`.",
                       paper=QUOTES["heights"])
    h = h.sort_values(["foot_radius_m", "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s"])
    if margin_mm is None and "margin_mm" in h.columns and h["margin_mm"].notna().any():
        margin_mm = float(h["margin_mm"].dropna().iloc[0])
    tested = h[h["diff_mm"].notna() & h.get("diff_ci_low_mm", h["diff_mm"]).notna()]
    n, m = len(h), len(tested)
    missing = f"; {n - m} of the {plural(n, 'AD condition')} had no accepted jumps on one side" if m < n else ""
    if m == 0:
        return Verdict("height", q, "not computed", f"No AD condition had accepted jumps for AD and for its CE{missing}.",
                       paper=QUOTES["heights"])
    span = _span(tested["diff_mm"], "mm")
    lows = tested["diff_ci_low_mm"] if "diff_ci_low_mm" in tested.columns else tested["diff_mm"]
    details = []
    has_test = {"noninferior", "noninferiority_p_value"} <= set(tested.columns) and margin_mm is not None
    for r in tested.itertuples():
        name = design.condition(r.foot_radius_m, r.extension_stiffness_n_per_m, r.ad_coefficient_kg_per_s)
        ci = (f" ({_ci(r.diff_ci_low_mm, r.diff_ci_high_mm, unit='mm')})"
              if finite(getattr(r, "diff_ci_low_mm", None)) else "")
        test = ""
        if has_test and finite(r.noninferiority_p_value):
            test = f", non-inferiority {_p(r.noninferiority_p_value, alpha)}"
            if finite(getattr(r, "equivalence_p_value", None)):
                test += f", equivalence (TOST) {_p(r.equivalence_p_value, alpha)}"
        details.append(f"{name}: AD - CE {r.diff_mm:+.1f} mm{ci}, {int(r.n_ad)} AD and {int(r.n_ce)} CE "
                       f"jumps{test}.")
    if margin_mm is None:
        text = (f"Not tested: the protocol declares no non-inferiority margin (analysis.height_margin_mm); "
                f"AD - CE apex height was {span} over {plural(m, 'AD condition')}, the lowest 95% CI bound "
                f"{float(lows.min()):+.1f} mm{missing}.")
        return Verdict("height", q, "untestable", text, tuple(details), QUOTES["heights"], testable=False)
    if has_test:
        ok = tested["noninferior"].fillna(False).astype(bool)
        ps = tested["noninferiority_p_value"].dropna()
        how = (f"one-sided non-inferiority test at alpha {alpha:g}, {_p_span(ps, alpha)}" if len(ps)
               else "one-sided non-inferiority test")
        if "equivalence_p_value" in tested.columns and tested["equivalence_p_value"].notna().any():
            eq = tested["equivalence_p_value"].dropna()
            how += f"; equivalent within \u00b1{margin_mm:g} mm by TOST in {int((eq < alpha).sum())} of {len(eq)}"
    else:
        ok = lows > -margin_mm
        how = "judged by the lower bound of each difference's 95% CI"
    good = int(ok.sum())
    if good == m:
        lead, answer = "Yes", "yes"
        claim = f"AD's apex height was non-inferior to CE's within {margin_mm:g} mm in {good} of {plural(m, 'AD condition')}"
    elif good:
        lead, answer = "Partly", "partly"
        claim = (f"AD's apex height was non-inferior to CE's within {margin_mm:g} mm in {good} of "
                 f"{plural(m, 'AD condition')}; in the other {m - good} a loss of {margin_mm:g} mm is not ruled out")
    else:
        lead, answer = "Not shown", "not shown"
        claim = f"a loss of {margin_mm:g} mm is not ruled out in any of the {plural(m, 'AD condition')}"
    text = f"{lead}: {claim} ({how}); AD - CE was {span}{missing}."
    return Verdict("height", q, answer, text, tuple(details), QUOTES["heights"])


# ---------------------------------------------------------------- the simulator beside the measurements


def _concordance(a: Sequence[float], b: Sequence[float]) -> tuple[int, int, int]:
    """(pairs ordered the same way, pairs ordered, pairs tied in either) over all pairs of cells."""
    same = total = tied = 0
    for i in range(len(a)):
        for j in range(i + 1, len(a)):
            sa, sb = np.sign(a[i] - a[j]), np.sign(b[i] - b[j])
            if sa == 0 or sb == 0:
                tied += 1
                continue
            total += 1
            same += int(sa == sb)
    return same, total, tied


def _inside_measured_ci(cells: pd.DataFrame, basis: str, table4: pd.DataFrame | None) -> tuple[int, int] | None:
    t4 = _rows(table4, "ci_low_pct", "ci_high_pct")
    if t4 is None:
        return None
    inside = total = 0
    for r in cells.itertuples():
        m = t4[np.isclose(t4["foot_radius_m"], r.foot_radius_m)
               & np.isclose(t4["extension_stiffness_n_per_m"], r.extension_stiffness_n_per_m)]
        if m.empty or not finite(m["ci_low_pct"].iloc[0]) or not finite(getattr(r, basis)):
            continue
        total += 1
        inside += int(m["ci_low_pct"].iloc[0] <= getattr(r, basis) <= m["ci_high_pct"].iloc[0])
    return (inside, total) if total else None


def simulator_verdict(design: Design, sim: SimulatorInputs, table4: pd.DataFrame | None) -> Verdict:
    """Whether the simulator orders the cells' savings as measured, how far its joules and apex heights are
    from the measured ones, and whether the per-stiffness CE calibration (paper 2.3.1) closes the gap."""
    q = "Does the simulator predict what was measured?"
    cond = _rows(sim.conditions, "mean_joules_per_jump", "joules")
    if cond is None:
        return Verdict("simulator", q, "not computed", "No simulator predictions beside measurements: run "
                       "`hopstudy predict PROTOCOL` after ingesting.")
    cond = cond[cond["mean_joules_per_jump"].notna() & cond["joules"].notna()]
    if cond.empty:
        return Verdict("simulator", q, "not computed", "No condition has a prediction and a measurement together.")
    parts, details = [], []
    answer = "partly"
    cells = _rows(sim.cells, "sim_savings_pct", "measured_savings_pct")
    basis = "sim_calibrated_savings_pct" if sim.calibrated else "sim_savings_pct"
    ordering_ok = None
    if cells is not None:
        cells = cells[cells[basis].notna() & cells["measured_savings_pct"].notna()]
        if len(cells) >= 2:
            same, total, tied = _concordance(cells[basis].round(1).tolist(),
                                             cells["measured_savings_pct"].round(1).tolist())
            ordering_ok = same == total if total else None
            ties = f" ({tied} tied)" if tied else ""
            parts.append(f"it orders the savings of the {design.cells(len(cells))} as measured in {same} of "
                         f"{plural(total, 'pair')}{ties}")
        elif len(cells) == 1:
            parts.append("with one cell there is no ordering of savings to compare")
        if len(cells):
            parts.append(f"it predicts savings of {_span(cells[basis], '%')} where {_span(cells['measured_savings_pct'], '%')}"
                         " were measured")
            inside = _inside_measured_ci(cells, basis, table4)
            if inside is not None:
                parts.append(f"{inside[0]} of the {plural(inside[1], 'predicted saving')} "
                             f"{'lies' if inside[0] == 1 else 'lie'} inside the measured 95% CI")
        for r in (cells.itertuples() if cells is not None else ()):
            details.append(f"{design.cell(r.foot_radius_m, r.extension_stiffness_n_per_m)}: saving simulated "
                           f"{r.sim_savings_pct:.1f} %" + (f" ({r.sim_calibrated_savings_pct:.1f} % calibrated)"
                                                           if finite(r.sim_calibrated_savings_pct) else "")
                           + f", measured {r.measured_savings_pct:.1f} %.")
    gap = cond["joules"] - cond["mean_joules_per_jump"]
    rel = 100 * gap / cond["mean_joules_per_jump"]
    parts.append(f"its raw joules per jump are {_span(gap, 'J')} off the measured means ({_span(rel, '%')})")
    if "apex_m" in cond.columns and "mean_apex_m" in cond.columns:
        ap = cond[cond["apex_m"].notna() & cond["mean_apex_m"].notna()]
        if len(ap):
            parts.append(f"its apex heights {_span(1000 * (ap['apex_m'] - ap['mean_apex_m']), 'mm')} off the "
                         "measured ones")
    explained = None
    if sim.calibrated and "calibrated_joules" in cond.columns:
        ad = cond[(cond["controller"] == "AD") & cond["calibrated_joules"].notna()]
        if len(ad):
            res = ad["calibrated_joules"] - ad["mean_joules_per_jump"]
            se = pd.to_numeric(ad.get("se_joules_per_jump"), errors="coerce")
            within = int((res.abs() <= Z95 * se).sum())
            explained = within == len(ad)
            word = "explains" if explained else "does not explain"
            parts.append(f"the per-stiffness CE calibration {word} the gap: after it the AD conditions are "
                         f"{_span(res, 'J')} off, {within} of {plural(len(ad), 'AD condition')} within 1.96 "
                         "standard errors of the measured mean")
    elif not sim.calibrated:
        parts.append("the predictions are not calibrated to the measured CE means, so whether the calibration "
                     "explains the gap is not known")
    if ordering_ok is True and explained is True:
        answer = "yes"
    elif ordering_ok is False and explained is False:
        answer = "no"
    text = "; ".join(parts)
    return Verdict("simulator", q, answer, text[0].upper() + text[1:] + ".", tuple(details))


def all_verdicts(design: Design, tables: dict[str, pd.DataFrame | None], margin_mm: float | None, alpha: float,
                 sim: SimulatorInputs) -> list[Verdict]:
    """Every claim's verdict, in the paper's order."""
    t4 = tables.get("table4_savings")
    return [savings_verdict(design, t4),
            coefficient_verdict(design, tables.get("table1_anova"), tables.get("savings_by_ad"), alpha),
            foot_verdict(design, t4),
            height_verdict(design, tables.get("heights_vs_ce"), margin_mm, alpha),
            simulator_verdict(design, sim, t4)]
