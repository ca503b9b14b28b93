"""One simulated jump: typed inputs and results around the numba kernel.

`mode="paper"` is the model as the paper describes it with consistent bookkeeping; `"published"`
reproduces the published code's bookkeeping quirks (simulator.md). Failed jumps carry a status
(`singular_leg`, `no_liftoff`, `no_touchdown`, `invalid_point`) and NaN energies, never a number
that looks valid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hopstudy import __version__
from hopstudy.errors import HopstudyError
from hopstudy.sim import layout

if TYPE_CHECKING:  # numba's kernel and pandas load when a jump is simulated here, not for a sweep's types
    import pandas as pd

SIMULATOR_VERSION = f"{__version__}+sim1"
MODES = ("paper", "published")
STATUS_NAMES = {
    layout.OK: "ok",
    layout.SINGULAR_LEG: "singular_leg",
    layout.NO_LIFTOFF: "no_liftoff",
    layout.NO_TOUCHDOWN: "no_touchdown",
    layout.INVALID_POINT: "invalid_point",
}


def is_published(mode: str) -> bool:
    """True for `published`, False for `paper`; anything else is a user error."""
    if mode not in MODES:
        raise HopstudyError(f"mode {mode!r}: choose 'paper' or 'published'")
    return mode == "published"


@dataclass(frozen=True)
class SimPoint:
    """One simulated condition. `ad_coefficient_kg_per_s = 0` is the compression-extension controller."""

    foot_radius_m: float
    extension_stiffness_n_per_m: float
    ad_coefficient_kg_per_s: float = 0.0
    kg_scale: float = 1.0
    bg_scale: float = 1.0
    v0_m_per_s: float = layout.DEFAULT_V0_M_PER_S
    dt_s: float = layout.DEFAULT_DT_S
    t_max_s: float = layout.DEFAULT_T_MAX_S

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> SimPoint:
        """Build from a dict or pandas row with grid column names (missing optional ones default)."""
        kwargs = {}
        for name in layout.IN_FIELDS:
            if name in values and values[name] is not None and not _is_nan(values[name]):
                kwargs[name] = float(values[name])
        return cls(**kwargs)

    def as_row(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in layout.IN_FIELDS], dtype=np.float64)


def _is_nan(value: Any) -> bool:
    return isinstance(value, float) and math.isnan(value)


@dataclass(frozen=True)
class JumpResult:
    """Cost and outcome of one jump. Energies in joules; positions in metres (x_f < 0 is below the surface)."""

    joules: float
    heat_j: float
    mechanical_j: float
    ground_j: float
    ground_spring_j: float
    ground_dissipation_j: float
    apex_m: float
    max_depth_m: float
    stance_s: float
    n_samples: int
    status: str

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def result_from_row(out: np.ndarray) -> JumpResult:
    """Turn one kernel output row (layout.OUT_FIELDS) into a JumpResult."""
    status = STATUS_NAMES[int(out[0])]
    spring, diss = float(out[4]), float(out[5])
    return JumpResult(
        joules=float(out[1]),
        heat_j=float(out[2]),
        mechanical_j=float(out[3]),
        ground_j=spring + diss,
        ground_spring_j=spring,
        ground_dissipation_j=diss,
        apex_m=float(out[6]),
        max_depth_m=float(out[7]),
        stance_s=float(out[8]),
        n_samples=int(out[9]),
        status=status,
    )


def simulate_jump(point: SimPoint, mode: str = "paper") -> JumpResult:
    """Simulate one jump of `point` in `mode`."""
    from hopstudy.sim import kernel

    out = kernel.jump_batch_serial(point.as_row()[None, :], is_published(mode))
    return result_from_row(out[0])


def trajectory(point: SimPoint | Mapping[str, Any], mode: str = "paper", every_s: float = 1e-4) -> pd.DataFrame:
    """The jump's state every `every_s` seconds (stance then flight), for the paper's Figures 1 and 8.

    Columns: t_s, phase ('stance'/'flight'), x_b_m, x_f_m, v_b_m_per_s, v_f_m_per_s, leg_force_n (force
    the leg pushes with, as applied), ground_force_n (upward force of the ground on the foot),
    ground_power_w (paper Eq. 2: minus the rate at which the foot gives energy to the ground),
    controller_mode ('compression'/'extension'), k_n_per_m, d_kg_per_s. The JumpResult's fields are
    in `df.attrs["jump"]`.
    """
    import pandas as pd

    from hopstudy.sim import kernel

    if not isinstance(point, SimPoint):
        point = SimPoint.from_mapping(point)
    published = is_published(mode)
    stride = max(1, int(every_s / point.dt_s + 0.5))
    capacity = int(2.0 * point.t_max_s / point.dt_s) // stride + 2
    rec = np.zeros((capacity, kernel.N_REC))
    out = np.empty(kernel.N_OUT)
    n = kernel.jump(point.as_row(), published, rec, stride, out)
    rec = rec[: min(n, capacity)]
    df = pd.DataFrame(rec, columns=list(kernel.REC_FIELDS))
    flight_start = out[10]
    if not math.isnan(flight_start):
        df = df[(df["flight"] == 1.0) | (df["t_s"] <= flight_start)]
    df = df.reset_index(drop=True)
    df.insert(1, "phase", np.where(df.pop("flight") == 1.0, "flight", "stance"))
    df["controller_mode"] = np.where(df.pop("extension") == 1.0, "extension", "compression")
    df = df[["t_s", "phase", "x_b_m", "x_f_m", "v_b_m_per_s", "v_f_m_per_s", "leg_force_n",
             "ground_force_n", "ground_power_w", "controller_mode", "k_n_per_m", "d_kg_per_s"]]
    df.attrs["jump"] = result_from_row(out).as_dict()
    return df


def ground_power_grid(radius_m: float, depth_max_m: float, speed_max_m_per_s: float, n: int = 90,
                      kg_scale: float = 1.0, bg_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Paper Eq. 2 over foot depth x foot velocity: P = -(k_g(x_f) |v_f| + d_g(x_f) |v_f|^3) while the foot
    intrudes (v_f < 0), zero when it withdraws (the bed has no restoring force). Returns (x_f, v_f, P)
    with P[i, j] at depth x_f[i] and velocity v_f[j] (paper Figure 1)."""
    depths = np.linspace(0.0, depth_max_m, n)
    velocities = np.linspace(-speed_max_m_per_s, 0.25 * speed_max_m_per_s, n)
    from hopstudy.sim import kernel

    f_k = np.empty(n)
    d_g = np.empty(n)
    for i, z in enumerate(depths):
        terms = kernel.ground_terms(float(z), float(radius_m))
        f_k[i] = kg_scale * terms[3]
        d_g[i] = bg_scale * terms[6]
    v = velocities[None, :]
    speed = np.where(v < 0, -v, 0.0)
    power = -(f_k[:, None] * speed + d_g[:, None] * speed ** 3)
    return -depths, velocities, power
