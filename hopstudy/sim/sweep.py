"""Sweeps of the jump simulator: grids, the sweep CSV contract, Dask, protocol grids, calibration offsets.

Grid CSV (system.md): one point per row, columns foot_radius_m, extension_stiffness_n_per_m,
ad_coefficient_kg_per_s (0 or empty: CE) and optional kg_scale, bg_scale, v0_m_per_s, dt_s
(defaults 1, 1, -1.0, 1e-6). Results repeat the grid's columns in the grid's order and add
RESULT_COLUMNS.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import sys
import uuid
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from hopstudy import userfiles
from hopstudy.errors import HopstudyError
from hopstudy.sim import compiled, layout
from hopstudy.sim.model import STATUS_NAMES, is_published

if TYPE_CHECKING:  # pandas and numba load when a frame is built or the JIT kernel runs, not for a CSV sweep
    import pandas as pd

REQUIRED_COLUMNS = ("foot_radius_m", "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s")
OPTIONAL_DEFAULTS = {"kg_scale": 1.0, "bg_scale": 1.0, "v0_m_per_s": layout.DEFAULT_V0_M_PER_S,
                     "dt_s": layout.DEFAULT_DT_S}
# The grid columns read as numbers (any other column is text).
NUMBER_COLUMNS = (*REQUIRED_COLUMNS, *OPTIONAL_DEFAULTS)
RESULT_COLUMNS = ("joules", "heat_j", "mechanical_j", "ground_j", "apex_m", "max_depth_m", "stance_s", "status")
DETAIL_COLUMNS = ("ground_spring_j", "ground_dissipation_j", "n_samples")
# Valid ranges of grid values: (low, high, low inclusive).
_RANGES = {
    "foot_radius_m": (0.0, 0.5, False),
    "extension_stiffness_n_per_m": (0.0, 1e5, False),
    "ad_coefficient_kg_per_s": (0.0, 1e5, True),
    "kg_scale": (0.0, 1e3, True),
    "bg_scale": (0.0, 1e3, True),
    "v0_m_per_s": (-20.0, 0.0, False),
    "dt_s": (0.0, layout.TICK_S, False),
}
DASK_CONNECT_TIMEOUT_S = 10.0
FIGURE2_AD_KG_PER_S = tuple(float(v) for v in np.arange(0.0, 961.0, 40.0))
FIGURE2_FEET_M = (0.038, 0.051)
FIGURE2_STIFFNESS_N_PER_M = (835.36, 1091.36)
FIGURE2_GROUND_SCALES = ((1.0, 1.0), (0.5, 0.5), (2.0, 2.0), (0.5, 2.0), (2.0, 0.5))


def _is_blank(value: Any) -> bool:
    return value is None or (isinstance(value, str) and value.strip() == "") or (
        isinstance(value, float) and math.isnan(value))


# A grid cell's number as a CSV writes one: ASCII digits, an optional sign, point and exponent. Python's
# float() takes more ('1_0', other scripts' digits), which pandas and a spreadsheet read otherwise.
PLAIN_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def _to_float(value: Any, where: str, column: str) -> float:
    try:
        number = float(value.strip() if isinstance(value, str) else value)
    except (TypeError, ValueError):
        raise HopstudyError(f"{where}: column {column}: {value!r} is not a number") from None
    if not math.isfinite(number):
        raise HopstudyError(f"{where}: column {column}: {value!r} is not a finite number")
    if isinstance(value, str) and not PLAIN_NUMBER.fullmatch(value.strip()):
        raise HopstudyError(f"{where}: column {column}: {value!r} is not a plain decimal number"
                            " (digits with an optional sign, point and exponent, e.g. 186 or 1.86e2)")
    return number


def grid_number(cell: str) -> float:
    """A checked grid cell's value (NaN when empty), the number validate_rows took it for."""
    return float(cell) if cell.strip() else math.nan


def validate_rows(columns: Sequence[str], records: Iterable[Mapping[str, Any]], source: str = "grid",
                  first_line: int = 2) -> np.ndarray:
    """Check a grid given as its column names and rows (mappings by column name) and return its
    simulator inputs as an n x IN_FIELDS float array (defaults filled).

    Errors name `source`, the line (row i is line `first_line + i`, i.e. the CSV line) and the column.
    """
    missing = [c for c in REQUIRED_COLUMNS[:2] if c not in columns]
    if missing:
        raise HopstudyError(f"{source}:1: missing column(s) {', '.join(missing)} "
                            f"(need {', '.join(REQUIRED_COLUMNS)})")
    rows = []
    for i, record in enumerate(records):
        where = f"{source}:{first_line + i}"
        values = []
        for column in layout.IN_FIELDS:
            raw = record.get(column)
            if column == "t_max_s":
                values.append(layout.DEFAULT_T_MAX_S)
                continue
            if _is_blank(raw):
                if column in REQUIRED_COLUMNS[:2]:
                    raise HopstudyError(f"{where}: column {column}: empty (a number is required)")
                values.append(0.0 if column == "ad_coefficient_kg_per_s" else OPTIONAL_DEFAULTS[column])
                continue
            number = _to_float(raw, where, column)
            low, high, inclusive = _RANGES[column]
            if not ((low <= number if inclusive else low < number) and number <= high):
                bound = "[" if inclusive else "("
                raise HopstudyError(f"{where}: column {column}: {number} is outside {bound}{low}, {high}]")
            values.append(number)
        rows.append(values)
    if not rows:
        raise HopstudyError(f"{source}: the grid has no points")
    return np.array(rows, dtype=np.float64)


def validate_grid(grid: pd.DataFrame, source: str = "grid", first_line: int = 2) -> pd.DataFrame:
    """validate_rows of a frame: its simulator inputs as floats (IN_FIELDS, defaults filled)."""
    import pandas as pd

    inputs = validate_rows(list(grid.columns), grid.to_dict("records"), source, first_line)
    return pd.DataFrame(inputs, columns=list(layout.IN_FIELDS))


def read_grid(path: str | Path) -> pd.DataFrame:
    """Read and validate a sweep grid CSV (errors name the file, line and column). The simulator's
    columns come back as floats (empty cells NaN), any other column as text."""
    import pandas as pd

    path = Path(path)
    data = read_grid_bytes(path)
    _refuse_repeated_columns(path, data)
    try:
        grid = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise HopstudyError(f"{path}: not a readable CSV grid: {str(exc).splitlines()[0]}") from None
    grid.columns = [c.strip() for c in grid.columns]
    validate_grid(grid, source=str(path))
    for column in NUMBER_COLUMNS:
        if column in grid.columns:
            grid[column] = np.array([grid_number(cell) for cell in grid[column]], dtype=np.float64)
    grid.attrs["source"] = str(path)
    return grid


def _refuse_repeated_columns(path: Path, data: bytes) -> None:
    """A column named twice in the header is refused: pandas would rename the second (`foot_radius_m.1`)
    and the sweep would silently run on the first."""
    first = data.decode("utf-8-sig", errors="replace").splitlines()[:1]
    names = [name.strip() for name in next(csv.reader(first), [])]
    repeated = sorted({name for name in names if name and names.count(name) > 1})
    if repeated:
        raise HopstudyError(f"{path}:1: column(s) {', '.join(repeated)} named more than once in the header")


def read_grid_bytes(path: Path) -> bytes:
    """A grid file's bytes: a regular file under the size limit, never a FIFO or device."""
    if not path.exists() and not path.is_symlink():
        raise HopstudyError(f"{path}: no such grid file")
    return userfiles.read_bytes(path, "grid")


def figure2_grid() -> pd.DataFrame:
    """The paper's Figure 2 style sweep: 25 AD coefficients (0 = CE, 40 kg/s steps to 960) x 2 feet
    x 2 extension stiffnesses x 5 ground scalings (kg_scale, bg_scale) = 500 points."""
    import pandas as pd

    rows = [
        {"foot_radius_m": foot, "extension_stiffness_n_per_m": k_e, "ad_coefficient_kg_per_s": ad,
         "kg_scale": kgs, "bg_scale": bgs}
        for kgs, bgs in FIGURE2_GROUND_SCALES
        for k_e in FIGURE2_STIFFNESS_N_PER_M
        for foot in FIGURE2_FEET_M
        for ad in FIGURE2_AD_KG_PER_S
    ]
    return pd.DataFrame(rows)


def simulate_chunk(params: np.ndarray, published: bool) -> np.ndarray:
    """One Dask task: a block of sweep points on one worker thread."""
    from hopstudy.sim import kernel

    return kernel.jump_batch_serial(np.ascontiguousarray(params, dtype=np.float64), published)


def _chunks(n: int, size: int) -> list[slice]:
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


class _NoProgress:
    """The progress bar where nobody sees one (stderr not a terminal): rich's costs a short sweep's start."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def add_task(self, *args: object, **kwargs: object) -> int:
        return 0

    def advance(self, *args: object) -> None:
        return None


def _progress(enabled: bool):
    if not enabled or not (sys.stderr.isatty() or os.environ.get("FORCE_TERMINAL")):
        return _NoProgress()
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("simulating"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    console=Console(stderr=True), disable=not enabled, transient=True)


def _threads() -> int:
    """Threads of a local sweep: NUMBA_NUM_THREADS if set, else one per CPU (numba's own default)."""
    value = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    return max(1, int(value)) if value.isdigit() else max(1, os.cpu_count() or 1)


def _run_local(params: np.ndarray, published: bool, progress: bool) -> np.ndarray:
    """Every point on this machine's cores: by the compiled kernel (compiled.py) on threads when it
    is there (built by the first sweep), else by numba's parallel JIT kernel. Both give the same bits."""
    batch = compiled.jump_batch()
    if batch is None:
        return _run_jit(params, published, progress)
    from concurrent.futures import ThreadPoolExecutor

    n = len(params)
    threads = _threads()
    parts = _chunks(n, max(1, min(16, math.ceil(n / (4 * threads)))))
    out = np.empty((n, layout.N_OUT))
    with _progress(progress) as bar, ThreadPoolExecutor(min(threads, len(parts))) as pool:
        task = bar.add_task("sweep", total=n)
        for part, block in zip(parts, pool.map(lambda part: batch(params[part], published), parts), strict=True):
            out[part] = block
            bar.advance(task, part.stop - part.start)
    return out


def _run_jit(params: np.ndarray, published: bool, progress: bool) -> np.ndarray:
    import numba

    from hopstudy.sim import kernel

    n = len(params)
    threads = numba.get_num_threads()
    size = max(threads, math.ceil(n / 50 / threads) * threads)
    out = np.empty((n, layout.N_OUT))
    with _progress(progress) as bar:
        task = bar.add_task("sweep", total=n)
        for part in _chunks(n, size):
            out[part] = kernel.jump_batch(params[part], published)
            bar.advance(task, part.stop - part.start)
    return out


def _run_dask(params: np.ndarray, published: bool, address: str, progress: bool) -> np.ndarray:
    from dask.distributed import Client, as_completed

    try:
        client = Client(address, timeout=f"{DASK_CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise HopstudyError(f"dask scheduler {address}: cannot connect: {exc}") from None
    try:
        n = len(params)
        threads = max(1, sum(client.nthreads().values()))
        size = max(1, math.ceil(n / (4 * threads)))
        parts = _chunks(n, size)
        futures = [client.submit(simulate_chunk, params[part], published, pure=False) for part in parts]
        index = {f.key: part for f, part in zip(futures, parts, strict=True)}
        out = np.empty((n, layout.N_OUT))
        with _progress(progress) as bar:
            task = bar.add_task("sweep", total=n)
            for future, block in as_completed(futures, with_results=True):
                part = index[future.key]
                out[part] = block
                bar.advance(task, part.stop - part.start)
        return out
    finally:
        client.close()


def simulate_inputs(params: np.ndarray, mode: str = "paper", dask_address: str | None = None,
                    progress: bool = True, detail: bool = False) -> dict[str, np.ndarray]:
    """Simulate validated inputs (n x IN_FIELDS, validate_rows) locally over all cores or on the Dask
    scheduler at `dask_address`; returns RESULT_COLUMNS (plus DETAIL_COLUMNS when `detail`) as arrays,
    status as names. Failed points have NaN energies and a status saying why."""
    published = is_published(mode)
    params = np.ascontiguousarray(params, dtype=np.float64)
    if dask_address:
        out = _run_dask(params, published, dask_address, progress)
    else:
        out = _run_local(params, published, progress)
    columns = {name: out[:, i] for i, name in enumerate(layout.OUT_FIELDS)}
    results = {
        "joules": columns["joules"],
        "heat_j": columns["heat_j"],
        "mechanical_j": columns["mechanical_j"],
        "ground_j": columns["ground_spring_j"] + columns["ground_dissipation_j"],
        "apex_m": columns["apex_m"],
        "max_depth_m": columns["max_depth_m"],
        "stance_s": columns["stance_s"],
        "status": np.array([STATUS_NAMES[int(s)] for s in columns["status"]], dtype=object),
    }
    if detail:
        results["ground_spring_j"] = columns["ground_spring_j"]
        results["ground_dissipation_j"] = columns["ground_dissipation_j"]
        results["n_samples"] = columns["n_samples"].astype(np.int64)
    return results


def run_sweep(grid: pd.DataFrame, mode: str = "paper", dask_address: str | None = None,
              progress: bool = True, detail: bool = False) -> pd.DataFrame:
    """Simulate every grid point; the grid's columns in order, then RESULT_COLUMNS
    (plus DETAIL_COLUMNS when `detail`). Locally over all cores, or on the Dask scheduler at
    `dask_address`. Failed points have NaN energies and a status saying why."""
    is_published(mode)
    inputs = validate_grid(grid, source=grid.attrs.get("source", "grid"))
    computed = simulate_inputs(inputs.to_numpy(dtype=np.float64), mode, dask_address, progress, detail)
    results = grid.copy()
    results = results.drop(columns=[c for c in (*RESULT_COLUMNS, *DETAIL_COLUMNS) if c in results.columns])
    for name, values in computed.items():
        results[name] = list(values) if name == "status" else values
    results.attrs = {}
    return results


def new_run_id(kind: str = "sweep") -> str:
    return f"{kind}-{datetime.now(UTC):%Y%m%dT%H%M%SZ}-{uuid.uuid4().hex[:8]}"


def protocol_grid(conditions: Iterable[Any]) -> pd.DataFrame:
    """Grid of a protocol's conditions (objects with condition_id, foot_radius_m,
    extension_stiffness_n_per_m, controller, ad_coefficient_kg_per_s); CE rows get an empty AD cell."""
    import pandas as pd

    rows = []
    for c in conditions:
        controller = str(c.controller).upper()
        if controller not in ("CE", "AD"):
            raise HopstudyError(f"condition {c.condition_id}: controller {c.controller!r} is not CE or AD")
        ad = c.ad_coefficient_kg_per_s
        if controller == "AD" and (ad is None or not ad > 0):
            raise HopstudyError(f"condition {c.condition_id}: AD needs a positive ad_coefficient_kg_per_s")
        rows.append({"condition_id": c.condition_id, "foot_radius_m": float(c.foot_radius_m),
                     "extension_stiffness_n_per_m": float(c.extension_stiffness_n_per_m),
                     "ad_coefficient_kg_per_s": float(ad) if controller == "AD" else math.nan})
    if not rows:
        raise HopstudyError("the protocol has no conditions to simulate")
    return pd.DataFrame(rows)


def _is_ce(ad: pd.Series) -> pd.Series:
    return ad.isna() | (ad == 0)


def calibration_offsets(pred: pd.DataFrame, measured_ce_means: dict[float, float]) -> dict[float, float]:
    """Paper 2.3.1: per extension stiffness, the constant (J) that makes the simulated CE jump match the
    measured CE mean: measured mean minus the mean over feet of the simulated CE joules at that
    stiffness (ok points only; when the run holds several ground scalings, the default ground
    kg_scale = bg_scale = 1; a protocol run on its bed's one scaling calibrates on that)."""
    import pandas as pd

    ce = pred[_is_ce(pd.to_numeric(pred["ad_coefficient_kg_per_s"], errors="coerce"))]
    for column in ("kg_scale", "bg_scale"):
        if column in ce.columns:
            scale = pd.to_numeric(ce[column], errors="coerce").fillna(1.0)
            if scale.nunique() > 1:
                ce = ce[scale == 1.0]
    if "status" in ce.columns:
        ce = ce[ce["status"] == "ok"]
    offsets = {}
    for stiffness, measured in measured_ce_means.items():
        same = ce[np.isclose(ce["extension_stiffness_n_per_m"].astype(float), float(stiffness), rtol=0, atol=1e-6)]
        if same.empty:
            raise HopstudyError(f"no simulated CE jump at extension stiffness {stiffness} N/m to calibrate against")
        per_foot = same.groupby("foot_radius_m")["joules"].mean()
        offsets[float(stiffness)] = float(measured) - float(per_foot.mean())
    return offsets


def apply_calibration(pred: pd.DataFrame, offsets: dict[float, float]) -> pd.DataFrame:
    """Copy of `pred` with calibration_offset_j (by extension stiffness; NaN where none) and
    calibrated_joules = joules + offset."""
    out = pred.copy()
    stiffness = out["extension_stiffness_n_per_m"].astype(float).to_numpy()
    offset = np.full(len(out), np.nan)
    for k, value in offsets.items():
        offset[np.isclose(stiffness, float(k), rtol=0, atol=1e-6)] = value
    out["calibration_offset_j"] = offset
    out["calibrated_joules"] = out["joules"].astype(float) + offset
    return out


def figure2_summary(results: pd.DataFrame, elbow_fraction: float = 0.9, apex_drop_m: float = 0.02) -> pd.DataFrame:
    """One row per Figure 2 curve (kg_scale, bg_scale, extension stiffness, foot): CE joules and apex,
    the cheapest comparable AD point and its saving, the elbow (smallest AD coefficient reaching
    `elbow_fraction` of that saving), and `apex_drop_ad_kg_per_s`, the first AD coefficient whose jump
    is more than `apex_drop_m` lower than the CE jump (there the damping term trips the liftoff test
    early; such jumps are cheap because they are low, so they are left out of the saving). Only `ok`
    points count."""
    import pandas as pd

    ok = results[results["status"] == "ok"].copy()
    ok["ad"] = pd.to_numeric(ok["ad_coefficient_kg_per_s"], errors="coerce").fillna(0.0)
    for column in ("kg_scale", "bg_scale"):
        ok[column] = pd.to_numeric(ok[column], errors="coerce").fillna(1.0) if column in ok else 1.0
    rows = []
    keys = ["kg_scale", "bg_scale", "extension_stiffness_n_per_m", "foot_radius_m"]
    for key, curve in ok.groupby(keys, sort=True):
        curve = curve.sort_values("ad")
        ce = curve[curve["ad"] == 0]
        ad = curve[curve["ad"] > 0]
        if ce.empty or ad.empty:
            continue
        ce_j = float(ce["joules"].iloc[0])
        ce_apex = float(ce["apex_m"].iloc[0])
        low = ad[ad["apex_m"] < ce_apex - apex_drop_m]
        comparable = ad[ad["apex_m"] >= ce_apex - apex_drop_m]
        row = dict(zip(keys, key, strict=True), ce_joules=ce_j, ce_apex_m=ce_apex,
                   apex_drop_ad_kg_per_s=float(low["ad"].iloc[0]) if len(low) else math.nan)
        if len(comparable):
            best = comparable.loc[comparable["joules"].idxmin()]
            saving = ce_j - float(best["joules"])
            reached = comparable[ce_j - comparable["joules"] >= elbow_fraction * saving]
            row.update(min_joules=float(best["joules"]), ad_at_min_kg_per_s=float(best["ad"]),
                       saving_pct=100.0 * saving / ce_j,
                       elbow_ad_kg_per_s=float(reached["ad"].iloc[0]) if saving > 0 else math.nan)
        rows.append(row)
    return pd.DataFrame(rows)
