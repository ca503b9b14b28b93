"""Simulator benchmarks: one jump, the paper's 24 conditions, a 500-point Figure 2 sweep (dt = 1e-6 s).

Baseline: the plain-Python loop of the same model (tests/sim_oracle.py), timed on one jump in the
same run; its 24- and 500-point figures are that time multiplied out. `--dask` also runs the sweep
on a two-worker LocalCluster.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numba
import sim_oracle

from hopstudy.sim.model import SimPoint, simulate_jump
from hopstudy.sim.sweep import figure2_grid, protocol_grid, run_sweep


def timed(fn, repeat: int = 1) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def paper_conditions():
    from hopstudy.protocol import load_protocol

    return load_protocol(ROOT / "protocols" / "roberts-koditschek-2021.toml").conditions()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--dask", action="store_true", help="also run the 500-point sweep on a LocalCluster")
    args = parser.parse_args()

    point = SimPoint(0.038, 835.36, 517.67)
    t0 = time.perf_counter()
    simulate_jump(point)
    run_sweep(figure2_grid().head(2), progress=False)
    warm_s = time.perf_counter() - t0
    one_s = timed(lambda: simulate_jump(point), repeat=7)
    oracle_s = timed(lambda: sim_oracle.simulate(0.038, 835.36, 517.67))
    grid24 = protocol_grid(paper_conditions())
    s24 = timed(lambda: run_sweep(grid24, progress=False), repeat=3)
    grid500 = figure2_grid()
    s500 = timed(lambda: run_sweep(grid500, progress=False))

    print(f"threads: {numba.get_num_threads()} (numba, {numba.threading_layer()})")
    print(f"first call (load/compile): {warm_s:.2f} s")
    print(f"one jump, dt=1e-6: {one_s * 1e3:.1f} ms   plain-Python loop: {oracle_s:.2f} s   "
          f"ratio {oracle_s / one_s:.0f}x   (target <= 50 ms)")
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
