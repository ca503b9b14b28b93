"""The simulator's command-level stages: predictions for a protocol and single-point trajectories."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from hopstudy.errors import HopstudyError
from hopstudy.sim.model import SimPoint, trajectory
from hopstudy.sim.sweep import calibration_offsets, predict_protocol, resolve_grid, sweep_file


@dataclass(frozen=True)
class PredictionRun:
    run_id: str
    predictions: pd.DataFrame
    calibration_offsets_j: dict[float, float]
    figure2_run_id: str | None
    summary: str


def predict_study(
    protocol_path, warehouse=None, mode: str = "paper", figure2: bool = False, dask_address: str | None = None,
    progress: bool = True,
) -> PredictionRun:
    """Simulate the protocol's conditions (and optionally the Figure 2 grid), store them, and calibrate
    against the measured CE means (paper 2.3.1) when measurements exist."""
    from hopstudy.protocol import load_protocol
    from hopstudy.store import Warehouse, plan_sql

    protocol = load_protocol(protocol_path)
    with Warehouse.open(warehouse) as wh:
        plan_sql.save_protocol(wh, protocol, str(protocol_path))
        pred = predict_protocol(protocol, wh, mode=mode, progress=progress, dask_address=dask_address)
        run_id = str(pred["run_id"].iloc[0])
        offsets = calibrate_run(wh, pred)
        fig2 = sweep_file("figure2", None, wh, mode, dask_address, progress=progress) if figure2 else None
    ok = pred[pred["status"] == "ok"]
    lines = [f"predictions {run_id}: {len(pred)} conditions, {len(ok)} ok ({mode} mode)"]
    for (foot, k), g in ok.groupby(["foot_radius_m", "extension_stiffness_n_per_m"]):
        ce = g[g["ad_coefficient_kg_per_s"].isna()]["joules"]
        ad = g[g["ad_coefficient_kg_per_s"].notna()]["joules"]
        if len(ce) and len(ad):
            saving = 100 * (ce.mean() - ad.mean()) / ce.mean()
            lines.append(f"  foot {foot:g} m, k {k:.2f} N/m: CE {ce.mean():.2f} J, AD mean {ad.mean():.2f} J"
                         f" ({saving:.1f}% saved)")
    if offsets:
        lines.append("  calibrated to measured CE means: " + ", ".join(
            f"{k:.2f} N/m {v:+.2f} J" for k, v in sorted(offsets.items())))
    else:
        lines.append("  no measured CE experiments yet: raw predictions only")
    if fig2 is not None:
        lines.append(f"figure 2 sweep {fig2.run_id}: {fig2.n_points} points, {fig2.n_ok} ok")
    return PredictionRun(run_id, pred, offsets, fig2.run_id if fig2 else None, "\n".join(lines))


def calibrate_run(wh, pred: pd.DataFrame) -> dict[float, float]:
    """Paper 2.3.1: store per-stiffness offsets making the run's simulated CE match the measured CE
    means; no measurements yet, no offsets (an empty dict)."""
    from hopstudy.store import sim_sql

    measured = sim_sql.measured_ce_means(wh)
    if not measured:
        return {}
    offsets = calibration_offsets(pred, measured)
    sim_sql.save_calibration(wh, str(pred["run_id"].iloc[0]), offsets)
    return offsets


def trajectory_file(grid, row: int, out_path, mode: str = "paper") -> Path:
    """Write the trajectory of grid row `row` (1 = first point) to a CSV."""
    table, _ = resolve_grid(grid)
    if not 1 <= row <= len(table):
        raise HopstudyError(f"{grid}: --trajectory {row}: the grid has rows 1-{len(table)}")
    if out_path is None:
        raise HopstudyError("sweep --trajectory needs --out FILE.csv")
    point = SimPoint.from_mapping(table.iloc[row - 1].to_dict())
    traj = trajectory(point, mode)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    traj.to_csv(out, index=False)
    return out


__all__ = ["PredictionRun", "calibrate_run", "predict_study", "sweep_file", "trajectory_file"]
