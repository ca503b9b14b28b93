"""Simulator benchmarks: one jump, the paper's 24 conditions, a 500-point Figure 2 sweep (dt = 1e-6 s).

Baseline: the plain-Python loop of the same model (tests/sim_oracle.py), timed on one jump in the
same run; its 24- and 500-point figures are that time multiplied out. One jump is timed best of
--repeat on one thread, as wall time and as the thread's CPU time (the latter is what a shared
machine's other load disturbs least), in both modes, with the largest difference of any result
field from the plain loop's. `--dask` also runs the sweep on a two-worker LocalCluster.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numba
import numpy as np
import sim_oracle

from hopstudy.sim import kernel
from hopstudy.sim.model import SimPoint, simulate_jump
from hopstudy.sim.sweep import figure2_grid, protocol_grid, run_sweep

ONE_JUMP_TARGET_S = 0.010
RESULT_FIELDS = ("joules", "heat_j", "mechanical_j", "ground_spring_j", "ground_dissipation_j", "apex_m",
                 "max_depth_m", "stance_s", "n_samples")


def timed(fn, repeat: int = 1) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def one_jump_best(point: SimPoint, published: bool, repeat: int) -> tuple[float, float]:
    """(wall s, thread CPU s) of the kernel's one jump on this thread, each the best of `repeat`."""
    row = point.as_row()
    rec = np.empty((0, kernel.N_REC))
    out = np.empty(kernel.N_OUT)
    kernel.jump(row, published, rec, 0, out)
    walls, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        kernel.jump(row, published, rec, 0, out)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.thread_time() - c0)
    return min(walls), min(cpus)


def oracle_difference(point: SimPoint, mode: str, want: dict) -> tuple[float, float]:
    """Largest absolute and relative difference of simulate_jump's result fields from the plain loop's."""
    got = simulate_jump(point, mode).as_dict()
    if got["status"] != want["status"]:
        raise SystemExit(f"{mode}: status {got['status']} but the plain loop says {want['status']}")
    worst_abs = worst_rel = 0.0
    for name in RESULT_FIELDS:
        a, b = float(got[name]), float(want[name])
        if math.isnan(a) and math.isnan(b):
            continue
        worst_abs = max(worst_abs, abs(a - b))
        worst_rel = max(worst_rel, abs(a - b) / abs(b) if b else abs(a - b))
    return worst_abs, worst_rel


def paper_conditions():
    from hopstudy.protocol import load_protocol

    return load_protocol(ROOT / "protocols" / "roberts-koditschek-2021.toml").conditions()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--dask", action="store_true", help="also run the 500-point sweep on a LocalCluster")
    parser.add_argument("--repeat", type=int, default=21, help="best of this many single jumps (default 21)")
    args = parser.parse_args()

    point = SimPoint(0.038, 835.36, 517.67)
    t0 = time.perf_counter()
    simulate_jump(point)
    simulate_jump(point, "published")
    run_sweep(figure2_grid().head(2), progress=False)
    warm_s = time.perf_counter() - t0
    print(f"first call (load/compile): {warm_s:.2f} s   load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    for mode in ("paper", "published"):
        c0 = time.perf_counter()
        want = sim_oracle.simulate(0.038, 835.36, 517.67, published=mode == "published")
        oracle_s = time.perf_counter() - c0
        wall_s, cpu_s = one_jump_best(point, mode == "published", args.repeat)
        worst_abs, worst_rel = oracle_difference(point, mode, want)
        print(f"one jump, dt=1e-6, {mode:9s}: {wall_s * 1e3:5.2f} ms (CPU {cpu_s * 1e3:5.2f} ms, best of {args.repeat})"
              f"   plain-Python loop: {oracle_s:.2f} s   ratio {oracle_s / wall_s:.0f}x"
              f"   vs loop: max abs {worst_abs:.2g}, max rel {worst_rel:.2g} (must be <= 1e-12)"
              f"   CPU / target {ONE_JUMP_TARGET_S * 1e3:.0f} ms: {cpu_s / ONE_JUMP_TARGET_S:.2f}"
              f"   load {os.getloadavg()[0]:.1f}")
    one_s = timed(lambda: simulate_jump(point), repeat=7)
    grid24 = protocol_grid(paper_conditions())
    s24 = timed(lambda: run_sweep(grid24, progress=False), repeat=3)
    grid500 = figure2_grid()
    s500 = timed(lambda: run_sweep(grid500, progress=False))

    print(f"threads: {numba.get_num_threads()} (numba, {numba.threading_layer()})")
    print(f"one jump through simulate_jump (one-row batch): {one_s * 1e3:.1f} ms   (system.md target <= 50 ms)")
    print(f"24 paper conditions: {s24:.2f} s   loop (x24): {24 * oracle_s:.0f} s   "
          f"ratio {24 * oracle_s / s24:.0f}x   (target <= 2 s)")
    print(f"500-point Figure 2 sweep: {s500:.2f} s ({s500 / 500 * 1e3:.1f} ms/point)   loop (x500): "
          f"{500 * oracle_s / 60:.0f} min   ratio {500 * oracle_s / s500:.0f}x   (target <= 30 s on 2 cores)")
    if args.dask:
        from dask.distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            run_sweep(grid500.head(4), dask_address=cluster.scheduler_address, progress=False)
            sd = timed(lambda: run_sweep(grid500, dask_address=cluster.scheduler_address, progress=False))
        print(f"500-point sweep on a 2-worker Dask LocalCluster: {sd:.2f} s")


if __name__ == "__main__":
    main()
