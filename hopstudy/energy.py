"""Passive-draw correction (study.md, raw-formats section 4).

`mAh = a + b * minutes` by least squares over the calibration points, with R^2, standard errors
and a 95% prediction interval. Energy per jump (`corrected_mAh * 3.6 * V / jumps`) has one home,
the warehouse's `experiments` view (store/migrations), so every reader gets the same number.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from hopstudy.errors import HopstudyError
from hopstudy.ingest.fields import CHARGED_MAH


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
    # What the prediction band needs: the mean calibration duration, the sum of squared deviations of
    # the durations, the residual variance and the t quantile of the band's level (None for n = 2).
    mean_duration_min: float | None = None
    sxx_min2: float | None = None
    residual_var_mah2: float | None = None
    t_quantile: float | None = None

    def at(self, duration_min):
        """Passive mAh drawn over `duration_min` minutes (a number or an array of them)."""
        return self.a_mah + self.b_mah_per_min * duration_min

    def prediction_band(self, duration_min):
        """(low, high) of the prediction interval of one new calibration run at `duration_min` (a number
        or an array); None when the fit has too few points for one (n = 2)."""
        if self.residual_var_mah2 is None:
            return None
        x = np.asarray(duration_min, dtype=float)
        half = self.t_quantile * np.sqrt(self.residual_var_mah2 * (
            1.0 + 1.0 / self.n + (x - self.mean_duration_min) ** 2 / self.sxx_min2))
        centre = self.at(x)
        if half.ndim == 0:
            return float(centre - half), float(centre + half)
        return centre - half, centre + half

    def as_dict(self) -> dict:
        return asdict(self)


def fit_passive(durations_min, charged_mah, *, at_duration_min: float, min_points: int = 3,
                min_r_squared: float = 0.95, source: object = "<passive>", level: float = 0.95) -> PassiveFit:
    """Least-squares line through the calibration points; refuses a fit that would be a guess, or
    one that is not finite or predicts a passive draw outside the plausible charge range."""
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
    se_a = se_b = s2 = t = None
    if n > 2:
        s2 = sse / (n - 2)
        se_b = math.sqrt(s2 / sxx)
        se_a = math.sqrt(s2 * (1.0 / n + xm ** 2 / sxx))
        from scipy import special  # here, not at import: ingesting a pot log never fits a line

        t = float(special.stdtrit(n - 2, 0.5 + level / 2))  # what stats.t.ppf computes, without loading stats
    fit = PassiveFit(a, b, r2, se_a, se_b, n, float(at_duration_min), at, None, None, float(xm), sxx, s2, t)
    band = fit.prediction_band(at_duration_min)
    if band is None:
        return fit
    return replace(fit, pi_low=band[0], pi_high=band[1])
