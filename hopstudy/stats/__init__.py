"""hopstudy.stats: the paper's tests and a careful analyst's additions, on plain arrays.

Array tests live in `core`; whole-design models (type II ANOVA, mixed model per day, power) in `models`.
"""

from hopstudy.stats.core import (
    AnovaResult,
    CompareResult,
    EffectSize,
    NonInferiorityResult,
    SavingsResult,
    VarianceFTestResult,
    adjust_pvalues,
    anova_oneway,
    as_dict,
    cohens_d,
    compare_two,
    eta_squared,
    hedges_g,
    noninferiority,
    omega_squared,
    percent_savings,
    variance_f_test,
)
from hopstudy.stats.models import (
    DESIGN_FACTORS,
    MixedModelResult,
    PowerResult,
    achieved_power,
    mixed_model_day,
    power_analysis,
    whole_design_anova,
)

__all__ = [
    "DESIGN_FACTORS",
    "AnovaResult",
    "CompareResult",
    "EffectSize",
    "MixedModelResult",
    "NonInferiorityResult",
    "PowerResult",
    "SavingsResult",
    "VarianceFTestResult",
    "achieved_power",
    "adjust_pvalues",
    "anova_oneway",
    "as_dict",
    "cohens_d",
    "compare_two",
    "eta_squared",
    "hedges_g",
    "mixed_model_day",
    "noninferiority",
    "omega_squared",
    "percent_savings",
    "power_analysis",
    "variance_f_test",
    "whole_design_anova",
]
