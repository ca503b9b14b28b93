"""SQL of the simulator stage: the `predictions` table (migration 0004_sim.sql) and the example jumps
the report draws (0009_example_jumps.sql). The stage passes in what the simulator computed; the store
knows the tables, not the simulator."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from hopstudy.errors import HopstudyError
from hopstudy.store.plan_sql import CONDITION_COLUMNS

if TYPE_CHECKING:  # a sweep stores its predictions without pandas
    import pandas as pd

_RESULT_COLUMNS = ("joules", "heat_j", "mechanical_j", "ground_j", "ground_spring_j", "ground_dissipation_j",
                   "apex_m", "max_depth_m", "stance_s", "n_samples")
_COLUMNS = ("run_id", "point_index", "sweep_name", "condition_id", "mode", "controller", "foot_radius_m",
            "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s", "kg_scale", "bg_scale", "v0_m_per_s",
            "dt_s", *_RESULT_COLUMNS, "status", "simulator_version")


def _names(table) -> list[str]:
    return list(table.columns) if hasattr(table, "columns") else list(table)


def _frame(df, inputs, run_id: str, sweep_name: str, mode: str, simulator_version: str) -> dict[str, np.ndarray]:
    """The rows to insert, as columns (numpy arrays: DuckDB scans them, NaN as NULL, without pandas)."""
    n = len(df["status"])
    names = _names(df)
    ad = np.asarray(inputs["ad_coefficient_kg_per_s"], dtype=float)
    status = np.array([str(s) for s in df["status"]], dtype=object)
    ok = status == "ok"
    if "condition_id" in names:
        condition = np.array([None if _missing(v) else v for v in df["condition_id"]], dtype=object)
    else:
        condition = np.full(n, None, dtype=object)
    frame = {
        "run_id": np.full(n, run_id, dtype=object),
        "point_index": np.arange(n, dtype=np.int32),
        "sweep_name": np.full(n, sweep_name, dtype=object),
        "condition_id": condition,
        "mode": np.full(n, mode, dtype=object),
        "controller": np.where(ad > 0, "AD", "CE").astype(object),
        "foot_radius_m": np.asarray(inputs["foot_radius_m"], dtype=float),
        "extension_stiffness_n_per_m": np.asarray(inputs["extension_stiffness_n_per_m"], dtype=float),
        "ad_coefficient_kg_per_s": np.where(ad > 0, ad, np.nan),
        "kg_scale": np.asarray(inputs["kg_scale"], dtype=float),
        "bg_scale": np.asarray(inputs["bg_scale"], dtype=float),
        "v0_m_per_s": np.asarray(inputs["v0_m_per_s"], dtype=float),
        "dt_s": np.asarray(inputs["dt_s"], dtype=float),
    }
    for column in _RESULT_COLUMNS:
        if column in names:
            values = _numbers(df[column])
        elif column == "ground_j" and {"ground_spring_j", "ground_dissipation_j"} <= set(names):
            values = _numbers(df["ground_spring_j"]) + _numbers(df["ground_dissipation_j"])
        else:
            values = np.full(n, np.nan)
        if column not in ("max_depth_m", "n_samples"):
            values = np.where(ok, values, np.nan)
        frame[column] = values
    frame["status"] = status
    frame["simulator_version"] = np.full(n, simulator_version, dtype=object)
    return frame


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value)) or repr(value) == "<NA>"


def _numbers(values) -> np.ndarray:
    """A result column as floats; anything that is not a number becomes NaN (NULL)."""
    try:
        return np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        import pandas as pd

        return pd.to_numeric(pd.Series(list(values)), errors="coerce").to_numpy(dtype=float)


def save_predictions(wh, df, inputs, *, run_id: str, sweep_name: str, mode: str, simulator_version: str) -> int:
    """Store a run's results (run_sweep output, optionally with condition_id: a frame, or a mapping of
    column names to arrays) under `run_id`, with the simulator inputs of each row as validated floats
    (`inputs`, defaults filled, a frame or a mapping by IN_FIELDS name); returns rows."""
    if mode not in ("paper", "published"):
        raise HopstudyError(f"mode {mode!r}: choose 'paper' or 'published'")
    n_inputs, n_results = len(inputs["dt_s"]), len(df["status"])
    if n_inputs != n_results:
        raise HopstudyError(f"predictions of {sweep_name}: {n_inputs} inputs for {n_results} results")
    frame = _frame(df, inputs, run_id, sweep_name, mode, simulator_version)
    columns = ", ".join(_COLUMNS)
    with wh.transaction() as con:
        exists = con.execute("SELECT count(*) FROM predictions WHERE run_id = ?", [run_id]).fetchall()[0][0]
        if exists:
            raise HopstudyError(f"predictions: run {run_id} is already stored")
        with wh.registered("_hopstudy_predictions", frame):
            con.execute(f"INSERT INTO predictions ({columns}) "
                        f"SELECT {columns} FROM _hopstudy_predictions ORDER BY point_index")
    return len(frame["status"])


def load_predictions(wh, run_id: str | None = None, sweep_name: str | None = None, mode: str | None = None,
                     latest: bool = False) -> pd.DataFrame:
    """Stored predictions, filtered by run, sweep name and mode; `latest` keeps only the newest matching run."""
    where, params = [], []
    for column, value in (("run_id", run_id), ("sweep_name", sweep_name), ("mode", mode)):
        if value is not None:
            where.append(f"{column} = ?")
            params.append(value)
    clause = f"WHERE {' AND '.join(where)}" if where else ""
    if latest:
        newest = wh.con.execute(
            f"SELECT run_id FROM predictions {clause} GROUP BY run_id ORDER BY max(created_at) DESC, run_id DESC "
            "LIMIT 1", params).fetchall()
        if not newest:
            return wh.con.execute("SELECT * FROM predictions WHERE false").df()
        clause = f"{clause} AND run_id = ?" if clause else "WHERE run_id = ?"
        params.append(newest[0][0])
    return wh.con.execute(f"SELECT * FROM predictions {clause} ORDER BY run_id, point_index", params).df()


def save_calibration(wh, run_id: str, offsets: dict[float, float]) -> int:
    """Set calibration_offset_j and calibrated_joules (joules + offset) of a run's rows, by extension
    stiffness; returns the number of rows updated."""
    updated = 0
    with wh.transaction() as con:
        for stiffness, offset in offsets.items():
            if not math.isfinite(float(offset)):
                raise HopstudyError(f"calibration offset for {stiffness} N/m is not a finite number")
            before = con.execute(
                "SELECT count(*) FROM predictions WHERE run_id = ? AND abs(extension_stiffness_n_per_m - ?) < 1e-6",
                [run_id, float(stiffness)]).fetchall()[0][0]
            con.execute(
                "UPDATE predictions SET calibration_offset_j = ?, calibrated_joules = joules + ? "
                "WHERE run_id = ? AND abs(extension_stiffness_n_per_m - ?) < 1e-6",
                [float(offset), float(offset), run_id, float(stiffness)])
            updated += before
    return updated


def measured_ce_means(wh, onto: dict[str, str]) -> dict[float, float]:
    """Measured CE joules per jump by extension stiffness over the experiments of the conditions `onto` maps
    (stored condition_id -> the predicted condition of the same code, see `hopstudy.versions.same_design`):
    the mean over feet of each predicted CE condition's mean over its usable experiments, of every version
    mapped onto it (like the simulated side of the calibration); empty if none."""
    if not wh.has_relation("experiments") or not onto:
        return {}
    rows = wh.con.execute(
        "SELECT c.extension_stiffness_n_per_m AS k, c.condition_id, e.joules_per_jump"
        " FROM experiments e JOIN conditions c USING (condition_id)"
        " WHERE c.controller = 'CE' AND e.status = 'ok' AND e.joules_per_jump IS NOT NULL"
        " AND list_contains(?, c.condition_id)",
        [list(onto)],
    ).fetchall()
    values: dict[tuple[float, str], list[float]] = {}
    for k, cid, joules in rows:
        values.setdefault((float(k), onto[cid]), []).append(float(joules))
    by_stiffness: dict[float, list[float]] = {}
    for (k, _), got in sorted(values.items()):
        by_stiffness.setdefault(k, []).append(math.fsum(got) / len(got))
    # exact sums: the means do not depend on the order the warehouse returns the rows in
    return {k: math.fsum(means) / len(means) for k, means in by_stiffness.items()}


def conditions_of(wh, condition_ids: list[str]) -> list[dict]:
    """The stored conditions of the given ids, with their codes and physical values."""
    cur = wh.con.execute(f"SELECT {CONDITION_COLUMNS} FROM conditions WHERE list_contains(?, condition_id)"
                         " ORDER BY protocol_id, study_order", [condition_ids])
    names = [d[0] for d in cur.description]
    return [dict(zip(names, row)) for row in cur.fetchall()]


_SAMPLE_COLUMNS = ("t_s", "phase", "x_b_m", "x_f_m", "v_b_m_per_s", "v_f_m_per_s", "leg_force_n", "ground_force_n",
                   "ground_power_w", "controller_mode", "k_n_per_m", "d_kg_per_s")
_JUMP_COLUMNS = ("joules", "heat_j", "mechanical_j", "ground_j", "ground_spring_j", "ground_dissipation_j", "apex_m",
                 "max_depth_m", "stance_s", "n_samples", "status")


def save_example_jumps(wh, run_id: str, mode: str, simulator_version: str, every_s: float, jumps,
                       ground: tuple[np.ndarray, np.ndarray, np.ndarray]) -> int:
    """Store the example jumps of prediction run `run_id`: `jumps` holds (controller, point, trajectory
    frame with the jump's results in attrs["jump"]); `ground` is (x_f, v_f, power[i, j]) of the ground's
    power function. One transaction; returns the number of samples stored."""
    import pandas as pd

    jump_rows, samples = [], []
    for controller, point, traj in jumps:
        result = traj.attrs["jump"]
        jump_rows.append({"run_id": run_id, "controller": controller, "mode": mode,
                          "foot_radius_m": float(point.foot_radius_m),
                          "extension_stiffness_n_per_m": float(point.extension_stiffness_n_per_m),
                          "ad_coefficient_kg_per_s": float(point.ad_coefficient_kg_per_s), "every_s": float(every_s),
                          **{c: result[c] for c in _JUMP_COLUMNS}, "simulator_version": simulator_version})
        part = traj[list(_SAMPLE_COLUMNS)].copy()
        part.insert(0, "sample_index", np.arange(len(part), dtype=np.int32))
        part.insert(0, "controller", controller)
        part.insert(0, "run_id", run_id)
        samples.append(part)
    x_f, v_f, power = ground
    depth_index, velocity_index = np.meshgrid(np.arange(len(x_f)), np.arange(len(v_f)), indexing="ij")
    grid = pd.DataFrame({"run_id": run_id, "foot_radius_m": float(jumps[0][1].foot_radius_m),
                         "depth_index": depth_index.ravel().astype(np.int32),
                         "velocity_index": velocity_index.ravel().astype(np.int32),
                         "x_f_m": np.asarray(x_f)[depth_index.ravel()], "v_f_m_per_s": np.asarray(v_f)[velocity_index.ravel()],
                         "power_w": np.asarray(power).ravel()})
    jump_frame = pd.DataFrame(jump_rows)
    sample_frame = pd.concat(samples, ignore_index=True)
    jump_cols = ", ".join(jump_frame.columns)
    sample_cols = ", ".join(sample_frame.columns)
    grid_cols = ", ".join(grid.columns)
    with wh.transaction() as con:
        with wh.registered("_hopstudy_example_jumps", jump_frame):
            con.execute(f"INSERT INTO example_jumps ({jump_cols}) SELECT {jump_cols} FROM _hopstudy_example_jumps")
        with wh.registered("_hopstudy_example_samples", sample_frame):
            con.execute(f"INSERT INTO example_jump_samples ({sample_cols}) "
                        f"SELECT {sample_cols} FROM _hopstudy_example_samples")
        with wh.registered("_hopstudy_ground_power", grid):
            con.execute(f"INSERT INTO ground_power_grid ({grid_cols}) SELECT {grid_cols} FROM _hopstudy_ground_power")
    return len(sample_frame)
