"""anova_oneway against the NIST StRD one-way ANOVA datasets.

Two checks per dataset:
1. Against the exact F of the float64 inputs, computed with rational arithmetic (fractions): a few
   ulps. This shows the algorithm loses nothing beyond the rounding of its own output.
2. Against NIST's certified values: the remaining error is the rounding of the decimal inputs to
   float64. A value of magnitude |x| is perturbed by up to u*|x| (u = 2^-53); against a residual SD
   s that is a relative change of u*|x|/s in each deviation, at most ~2x that in a sum of squares and
   ~4x in F, a ratio of two such sums. The bound asserted is 4*u*max|x|/s (+ a few ulps), and the
   correct significant digits of F must reach the bound stated per dataset below (certified values
   only: never another library's current rounding, which moves between releases).
"""

from __future__ import annotations

import json
import math
from fractions import Fraction

import numpy as np
import pandas as pd
import pytest
from conftest import fixture_path
from scipy import stats

from hopstudy.stats import anova_oneway

NIST = fixture_path("nist_anova")
DATASETS = sorted(p.stem for p in NIST.glob("*.json"))
U = 2.0**-53
# Correct significant digits of F against NIST's certified value, per dataset. They follow from the
# bound above: SiRstv and SmLs01-03 (short inputs, exact in float64 or nearly) reach 13-14; AtmWtAg and
# SmLs04-06 (values ~1e6 times their residual SD) about 10; SmLs07-09 (~1e12 times) about 4.
MIN_DIGITS = {"SiRstv": 13, "AtmWtAg": 10, "SmLs01": 14, "SmLs02": 14, "SmLs03": 14, "SmLs04": 10,
              "SmLs05": 10, "SmLs06": 10, "SmLs07": 4, "SmLs08": 4, "SmLs09": 4}


def test_all_eleven_datasets_present():
    assert DATASETS == sorted(MIN_DIGITS)


def _load(name: str) -> tuple[list[np.ndarray], dict]:
    frame = pd.read_csv(NIST / f"{name}.csv")
    groups = [g["value"].to_numpy(dtype=float) for _, g in frame.groupby("group", sort=True)]
    return groups, json.loads((NIST / f"{name}.json").read_text())["certified"]


def _exact(groups: list[np.ndarray]) -> dict[str, float]:
    """F and sums of squares of the float64 values, in exact rational arithmetic."""
    fr = [[Fraction(float(v)) for v in g] for g in groups]
    n_total, k = sum(len(g) for g in fr), len(fr)
    means = [sum(g) / len(g) for g in fr]
    grand = sum(sum(g) for g in fr) / n_total
    ss_b = sum(len(g) * (m - grand) ** 2 for g, m in zip(fr, means))
    ss_w = sum(sum((v - m) ** 2 for v in g) for g, m in zip(fr, means))
    return {"F": float((ss_b / (k - 1)) / (ss_w / (n_total - k))), "ss_between": float(ss_b),
            "ss_within": float(ss_w)}


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


@pytest.mark.parametrize("name", DATASETS)
def test_nist_dataset(name: str):
    groups, cert = _load(name)
    res = anova_oneway(groups)
    assert res.note == ""
    assert (res.df_between, res.df_within) == (cert["df_between"], cert["df_within"])
    assert res.k_groups == len(groups) and res.n_total == sum(g.size for g in groups)

    exact = _exact(groups)
    for key, ours in (("F", res.statistic), ("ss_between", res.ss_between), ("ss_within", res.ss_within)):
        assert _rel(ours, exact[key]) < 8 * U, key

    bound = 4 * U * max(float(np.max(np.abs(g))) for g in groups) / cert["residual_sd"] + 8 * U
    for key, ours in (("F", res.statistic), ("ss_between", res.ss_between), ("ss_within", res.ss_within),
                      ("ms_between", res.ms_between), ("ms_within", res.ms_within),
                      ("r_squared", res.r_squared)):
        assert _rel(ours, cert[key]) < bound, (key, _rel(ours, cert[key]), bound)
    assert _rel(math.sqrt(res.ms_within), cert["residual_sd"]) < bound

    err = _rel(res.statistic, cert["F"])
    digits = 16.0 if err == 0 else -math.log10(err)
    assert digits >= MIN_DIGITS[name], digits
    assert res.pvalue == pytest.approx(stats.f.sf(cert["F"], cert["df_between"], cert["df_within"]),
                                       rel=max(1e-9, 1e3 * bound), abs=1e-300)
