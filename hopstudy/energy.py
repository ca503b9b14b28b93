"""Passive-draw correction and energy per jump (study.md, raw-formats section 4).

`mAh = a + b * minutes` by least squares over the calibration points, with R^2, standard errors
and a 95% prediction interval; `joules_per_jump = corrected_mAh * 3.6 * V / jumps`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from hopstudy.errors import HopstudyError

COULOMBS_PER_MAH = 3.6


@dataclass(frozen=True)
class PassiveFit:
    a_mah: float
    b_mah_per_min: float
    r_squared: float
    se_a: float | None
    se_b: float | None
    n: int
    duration_min: float
    predicted_mah: float
    pi_low: float | None
    pi_high: float | None

    def at(self, duration_min: float) -> float:
        """Passive mAh drawn over `duration_min` minutes."""
        return self.a_mah + self.b_mah_per_min * duration_min

    def as_dict(self) -> dict:
        return asdict(self)


def fit_passive(durations_min, charged_mah, *, at_duration_min: float, min_points: int = 3,
                min_r_squared: float = 0.95, source: object = "<passive>", level: float = 0.95) -> PassiveFit:
    """Least-squares line through the calibration points; refuses a fit that would be a guess, or
    one that is not finite or predicts a passive draw outside the plausible charge range."""
    from hopstudy.ingest.fields import CHARGED_MAH  # here: the ingest package imports this module

    x = np.asarray(durations_min, dtype=float)
    y = np.asarray(charged_mah, dtype=float)
    n = int(x.size)
    if n < min_points:
        raise HopstudyError(f"{source}: {n} calibration points; the protocol needs at least {min_points}")
    if np.ptp(x) == 0:
        raise HopstudyError(f"{source}: every calibration point has the same duration; no line can be fitted")
    xm, ym = x.mean(), y.mean()
    sxx = float(((x - xm) ** 2).sum())
    b = float(((x - xm) * (y - ym)).sum() / sxx)
    a = float(ym - b * xm)
    resid = y - (a + b * x)
    sse = float((resid ** 2).sum())
    sst = float(((y - ym) ** 2).sum())
    r2 = 1.0 if sst == 0 else 1.0 - sse / sst
    if not all(math.isfinite(v) for v in (a, b, r2, sse)):
        raise HopstudyError(f"{source}: passive-draw fit is not finite (a = {a:g}, b = {b:g}, R^2 = {r2:g});"
                            " check the calibration points")
    if not r2 >= min_r_squared:  # written so that NaN fails
        raise HopstudyError(
            f"{source}: passive-draw fit R^2 = {r2:.4f} is below the protocol's floor {min_r_squared}"
        )
    at = float(a + b * at_duration_min)
    if not CHARGED_MAH.holds(at):
        raise HopstudyError(f"{source}: passive-draw fit predicts {at:g} mAh at {at_duration_min:g} min, which no"
                            f" passive draw can be ({CHARGED_MAH.low:g}-{CHARGED_MAH.high:g} mAh)")
    se_a = se_b = lo = hi = None
    if n > 2:
        s2 = sse / (n - 2)
        se_b = math.sqrt(s2 / sxx)
        se_a = math.sqrt(s2 * (1.0 / n + xm ** 2 / sxx))
        t = float(stats.t.ppf(0.5 + level / 2, n - 2))
        half = t * math.sqrt(s2 * (1.0 + 1.0 / n + (at_duration_min - xm) ** 2 / sxx))
        lo, hi = at - half, at + half
    return PassiveFit(a, b, r2, se_a, se_b, n, float(at_duration_min), at, lo, hi)


def joules_per_jump(corrected_mah: float, voltage_v: float, jumps: int) -> float | None:
    """Energy per jump; None for a corrected charge at or below zero (the experiment is excluded).
    A charge, voltage or jump count that is not a finite positive number is an error, never an energy."""
    if not all(math.isfinite(v) for v in (corrected_mah, voltage_v, jumps)) or not (voltage_v > 0 and jumps > 0):
        raise HopstudyError(f"no energy from {corrected_mah!r} mAh at {voltage_v!r} V over {jumps!r} jumps")
    if not corrected_mah > 0:
        return None
    return corrected_mah * COULOMBS_PER_MAH * voltage_v / jumps
