"""The simulator's stages: `hopstudy predict` and `hopstudy sweep`, from the simulator to the warehouse.

`hopstudy.sim` simulates (arrays and typed values in, results out); this module stores what it
computes in the `predictions` table, calibrates a protocol run to the measured CE means (paper
section 2.3.1) and stores the example jumps the report draws (Figures 1 and 8), so the report
reads the simulator's output from the warehouse and never runs it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hopstudy.errors import HopstudyError
from hopstudy.sim import gridfile, layout
from hopstudy.sim.model import SIMULATOR_VERSION, SimPoint, ground_power_grid, is_published, trajectory
from hopstudy.sim.sweep import (
    DETAIL_COLUMNS,
    calibration_offsets,
    figure2_grid,
    new_run_id,
    protocol_grid,
    read_grid,
    run_sweep,
    simulate_inputs,
    validate_grid,
    validate_rows,
)

if TYPE_CHECKING:
    import pandas as pd  # a sweep of a plain grid file runs without pandas (hopstudy.sim.gridfile)

    from hopstudy.protocol import Protocol  # pydantic and its plugin scan, not needed by `hopstudy sweep`
    from hopstudy.store.db import Warehouse  # DuckDB loads while a sweep's jumps run (start_sweep)

NAMED_GRIDS = {"figure2": figure2_grid}
# The example jumps are sampled every 0.2 ms: enough for the figures, a few thousand rows each.
TRAJECTORY_EVERY_S = 2e-4


@dataclass(frozen=True)
class SweepRun:
    """What `sweep_file` did: the run id, the results (contract columns: a frame, or the columns the
    frame is made of when it is first asked for), where they went."""

    run_id: str
    contract: pd.DataFrame | Mapping[str, np.ndarray]
    out_path: Path | None
    n_points: int
    n_ok: int
    stored: bool

    @property
    def results(self) -> pd.DataFrame:
        import pandas as pd

        if isinstance(self.contract, pd.DataFrame):
            return self.contract
        return pd.DataFrame({name: list(values) if values.dtype == object else values
                             for name, values in self.contract.items()})


@dataclass(frozen=True)
class PredictionRun:
    run_id: str
    predictions: pd.DataFrame
    calibration_offsets_j: dict[float, float]
    figure2_run_id: str | None
    summary: str


def resolve_grid(grid: str | Path | pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """A grid CSV path, the name of a built-in grid ('figure2') or a grid already in memory;
    returns (grid, sweep name)."""
    if not isinstance(grid, (str, Path)):
        return grid, str(grid.attrs.get("source", "grid"))
    if _is_named(grid):
        return NAMED_GRIDS[str(grid)](), str(grid)
    return read_grid(Path(grid)), Path(grid).stem


def _is_named(grid: str | Path) -> bool:
    """`grid` is a built-in grid's name (and no file of that name exists)."""
    return not Path(grid).exists() and str(grid) in NAMED_GRIDS


def store_results(wh: Warehouse, results: pd.DataFrame | Mapping[str, np.ndarray], run_id: str, sweep_name: str,
                  mode: str, inputs: np.ndarray | None = None) -> int:
    """Store simulated points (run_sweep output with detail, optionally with condition_id) as one run;
    `results` may be columns (names to arrays) when `inputs`, their validated simulator inputs
    (n x IN_FIELDS, validate_rows), are given."""
    from hopstudy.store import sim_sql

    if inputs is None:
        table: Any = validate_grid(results, source=f"predictions of {sweep_name}")
    else:
        table = dict(zip(layout.IN_FIELDS, inputs.T, strict=True))
    return sim_sql.save_predictions(wh, results, table, run_id=run_id, sweep_name=sweep_name, mode=mode,
                                    simulator_version=SIMULATOR_VERSION)


def _on_thread(fn: Callable[..., Any], *args: Any) -> Future:
    """fn(*args) on a daemon thread of its own (the kernel releases the GIL), as a Future."""
    future: Future = Future()

    def run() -> None:
        try:
            future.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 (handed to the caller of result())
            future.set_exception(exc)

    threading.Thread(target=run, name="hopstudy-sweep", daemon=True).start()
    return future


def _done(value: Any) -> Future:
    future: Future = Future()
    future.set_result(value)
    return future


@dataclass(frozen=True)
class PendingSweep:
    """A grid read and checked, its simulation under way (start_sweep); sweep_file stores and writes it."""

    name: str
    mode: str
    plain: gridfile.PlainGrid | None
    inputs: np.ndarray | None
    running: Future


def start_sweep(grid: str | Path | pd.DataFrame, mode: str = "paper", dask_address: str | None = None,
                progress: bool = True) -> PendingSweep:
    """Read and check a grid (file, built-in name or frame) and start simulating it. A plain grid file
    (hopstudy.sim.gridfile) is simulated without pandas, on a thread, so that the warehouse can open
    meanwhile; any other grid, or a sweep on Dask, before this returns."""
    plain = _plain_grid(grid)
    if plain is None:
        table, name = resolve_grid(grid)
        is_published(mode)
        results = run_sweep(table, mode=mode, dask_address=dask_address, progress=progress, detail=True)
        return PendingSweep(name, mode, None, None, _done(results))
    is_published(mode)
    inputs = validate_rows(plain.columns, plain.records(), plain.source)
    if dask_address:
        running = _done(simulate_inputs(inputs, mode, dask_address, progress, True))
    else:
        running = _on_thread(simulate_inputs, inputs, mode, None, progress, True)
    return PendingSweep(Path(grid).stem, mode, plain, inputs, running)


def sweep_file(wh: Warehouse | None, grid: str | Path | pd.DataFrame | PendingSweep,
               out_path: str | Path | None = None, mode: str = "paper", dask_address: str | None = None,
               progress: bool = True, sweep_name: str | None = None) -> SweepRun:
    """The `hopstudy sweep` stage: read a grid (file, built-in name or frame), simulate it, write the
    results CSV (if `out_path`) and store them in the `predictions` table (if `wh`). `grid` may be a
    sweep start_sweep started (its mode and Dask address are then the start's): the command starts it
    before it opens the warehouse. For a plain grid file the CSV has the bytes pandas' to_csv writes."""
    pending = grid if isinstance(grid, PendingSweep) else start_sweep(grid, mode, dask_address, progress)
    results = pending.running.result()
    if pending.plain is None:
        contract: Any = results.drop(columns=list(DETAIL_COLUMNS))
    else:
        results = gridfile.results_columns(pending.plain, results)
        contract = {name: values for name, values in results.items() if name not in DETAIL_COLUMNS}
    run_id = new_run_id("sweep")
    name = sweep_name or pending.name
    if wh is not None:
        store_results(wh, results, run_id, name, pending.mode, pending.inputs)
    written = None
    if out_path is not None:
        written = Path(out_path)
        written.parent.mkdir(parents=True, exist_ok=True)
        if pending.plain is None:
            contract.to_csv(written, index=False)
        else:
            gridfile.write_results_csv(written, contract)
    return SweepRun(run_id=run_id, contract=contract, out_path=written, n_points=len(contract["status"]),
                    n_ok=int((contract["status"] == "ok").sum()), stored=wh is not None)


def _plain_grid(grid) -> gridfile.PlainGrid | None:
    """`grid` read by the csv module when it names a plain grid file (not a built-in grid's name)."""
    if not isinstance(grid, (str, Path)) or _is_named(grid):
        return None
    return gridfile.read_plain_grid(Path(grid))


def predict_protocol(wh: Warehouse | None, protocol, mode: str = "paper", progress: bool = False,
                     dask_address: str | None = None) -> pd.DataFrame:
    """Every condition of `protocol` (an object with `conditions()`, or an iterable of conditions)
    through the simulator, stored in `predictions` under one run id (when `wh`). Returns
    condition_id, the grid columns, the results and run_id."""
    conditions = protocol.conditions() if hasattr(protocol, "conditions") else protocol
    grid = protocol_grid(conditions)
    bed = getattr(protocol, "bed", None)
    if bed is not None:
        grid["kg_scale"], grid["bg_scale"] = bed.ground_scales
    results = run_sweep(grid, mode=mode, dask_address=dask_address, progress=progress, detail=True)
    run_id = new_run_id("predict")
    name = getattr(protocol, "protocol_id", None) or getattr(protocol, "name", None) or "protocol"
    if wh is not None:
        store_results(wh, results, run_id, f"protocol:{name}", mode)
    results["run_id"] = run_id
    return results


def calibrate_run(wh: Warehouse, pred: pd.DataFrame) -> dict[float, float]:
    """Paper 2.3.1: store per-stiffness offsets making the run's simulated CE match the measured CE
    means of the run's conditions, pooled by code over every stored version of the same design (as
    `hopstudy analyze` pools them); never another design's, whose medium and bed may differ. No
    measurements yet, no offsets (an empty dict)."""
    from hopstudy.store import sim_sql, stats_sql
    from hopstudy.versions import same_design

    conditions = [str(c) for c in pred["condition_id"].dropna().unique()]
    target = sim_sql.conditions_of(wh, conditions)
    stored = {pid: frame.to_dict("records") for pid, frame in stats_sql.conditions_by_version(wh).items()}
    onto = same_design(target, stored)[1] if target else {}
    measured = sim_sql.measured_ce_means(wh, onto)
    if not measured:
        return {}
    offsets = calibration_offsets(pred, measured)
    sim_sql.save_calibration(wh, str(pred["run_id"].iloc[0]), offsets)
    return offsets


def example_points(protocol: Protocol) -> tuple[SimPoint, SimPoint]:
    """The paper's example condition for Figures 1 and 8, as a CE and an AD jump: the smallest foot,
    the softest extension spring and the middle AD coefficient of the protocol."""
    conditions = protocol.conditions()
    foot = min(c.foot_radius_m for c in conditions)
    k = min(c.extension_stiffness_n_per_m for c in conditions)
    ad = sorted({c.ad_coefficient_kg_per_s for c in conditions if c.controller == "AD"})
    if not ad:
        raise HopstudyError(f"protocol {protocol.protocol_id}: no AD condition to draw an example jump of")
    kg, bg = protocol.bed.ground_scales
    return SimPoint(foot, k, 0.0, kg, bg), SimPoint(foot, k, ad[len(ad) // 2], kg, bg)


def store_example_jumps(wh: Warehouse, run_id: str, protocol: Protocol, mode: str = "paper") -> int:
    """Simulate the example CE and AD jumps, and the ground's power function (paper Eq. 2) over the
    depths and foot speeds their stances reach, and store them under the prediction run `run_id`;
    returns the number of trajectory samples stored."""
    from hopstudy.store import sim_sql

    ce_point, ad_point = example_points(protocol)
    kg, bg = protocol.bed.ground_scales
    ce = trajectory(ce_point, mode=mode, every_s=TRAJECTORY_EVERY_S)
    ad = trajectory(ad_point, mode=mode, every_s=TRAJECTORY_EVERY_S)
    stance = [t[t["phase"] == "stance"] for t in (ce, ad)]
    depth_max = max(0.01, 1.1 * max(float(-s["x_f_m"].min()) for s in stance))
    speed_max = max(0.2, 1.05 * max(float(-s["v_f_m_per_s"].min()) for s in stance))
    x_f, v_f, power = ground_power_grid(ce_point.foot_radius_m, depth_max, speed_max, kg_scale=kg, bg_scale=bg)
    jumps = [(controller, point, traj) for controller, point, traj in (("CE", ce_point, ce), ("AD", ad_point, ad))]
    return sim_sql.save_example_jumps(wh, run_id, mode, SIMULATOR_VERSION, TRAJECTORY_EVERY_S, jumps,
                                      (x_f, v_f, power))


def predict_study(wh: Warehouse, protocol: Protocol, source_path: str | Path | None = None, mode: str = "paper",
                  figure2: bool = False, dask_address: str | None = None, progress: bool = True) -> PredictionRun:
    """The `hopstudy predict` stage: simulate the protocol's conditions, store them with the example
    jumps the report draws, calibrate against the measured CE means (paper 2.3.1) when measurements
    exist, and optionally run the paper's Figure 2 sweep."""
    from hopstudy.store import plan_sql

    plan_sql.save_protocol(wh, protocol, None if source_path is None else str(source_path))
    pred = predict_protocol(wh, protocol, mode=mode, progress=progress, dask_address=dask_address)
    run_id = str(pred["run_id"].iloc[0])
    store_example_jumps(wh, run_id, protocol, mode)
    offsets = calibrate_run(wh, pred)
    fig2 = sweep_file(wh, "figure2", None, mode, dask_address, progress=progress) if figure2 else None
    return PredictionRun(run_id, pred, offsets, fig2.run_id if fig2 else None,
                         _summary(run_id, pred, offsets, fig2, mode))


def _summary(run_id: str, pred: pd.DataFrame, offsets: dict[float, float], fig2: SweepRun | None,
             mode: str) -> str:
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
        lines.append("  no measured CE experiments of these conditions yet: raw predictions only")
    if fig2 is not None:
        lines.append(f"figure 2 sweep {fig2.run_id}: {fig2.n_points} points, {fig2.n_ok} ok")
    return "\n".join(lines)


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


__all__ = ["PredictionRun", "SweepRun", "calibrate_run", "example_points", "predict_protocol", "predict_study",
           "resolve_grid", "start_sweep", "store_example_jumps", "store_results", "sweep_file",
           "trajectory_file"]
