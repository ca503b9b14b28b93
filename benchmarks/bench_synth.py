"""Synthetic-study writing speed beside the pot-log reader on the same files, measured in the same run.

    python benchmarks/bench_synth.py                  # the demo's study (300 experiments, 215 s logs)
    python benchmarks/bench_synth.py --workers 1,2    # the whole write on 1 and on 2 processes
    python benchmarks/bench_synth.py --ingest         # also the whole `ingest` stage on the written study

Prints the load average (the machine is shared: compare only figures from one run), one demo-sized
pot log written in this process (lines/s on one core, best of several), the demo's whole study
written by `write_study` (time, pot-log lines/s and CPU time, per number of workers; with every
core busy elsewhere the kernel's per-session fair share, not the worker count, bounds the wall
time, so compare CPU time too), and the baseline: every
generated pot log read back by `hopstudy.ingest.stringpot.read_pot_log` in this process (lines/s
on one core), optionally the `ingest` stage on the whole study, and the ratios.
"""

from __future__ import annotations

import argparse
import inspect
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROTOCOL = ROOT / "protocols" / "roberts-koditschek-2021.toml"
SEED = 2025


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} ({os.cpu_count()} cores)"


def one_log(tmp: Path, repeat: int) -> float:
    """Lines/s of one demo-sized pot log (215 s, 25 jumps) written in this process, best of `repeat`."""
    from hopstudy.synth.potlog import parametric_apex_com_m, write_pot_log

    apex = parametric_apex_com_m(25, SEED + 1, 0.386, 0.007)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        truth = write_pot_log(tmp / "one.pot", "D01-E01", apex_com_m=apex, seed=SEED * 104729 + 1, duration_s=215.0)
        best = min(best, time.perf_counter() - t0)
    lines = truth.n_data_lines + 8
    print(f"one pot log ({lines:,} lines), one core     {best * 1e3:8.1f} ms  {lines / best / 1e6:6.2f} M lines/s")
    return lines / best


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished children (the workers)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def demo_study(raw: Path, workers: int | None):
    """The demo's study exactly as `hopstudy demo` writes it; returns (seconds, CPU seconds, pot-log lines)."""
    from hopstudy.demo import FULL, _demo_effects, _note_unplanned, lab_deviations
    from hopstudy.plan import make_plan
    from hopstudy.protocol import load_protocol
    from hopstudy.synth.study import write_study

    protocol = load_protocol(PROTOCOL)
    plan = make_plan(protocol, FULL.days, FULL.per_day, "auto", SEED)
    deviations = lab_deviations(plan.slots, SEED)
    extra = {"workers": workers} if "workers" in inspect.signature(write_study).parameters else {}
    t0, cpu0 = time.perf_counter(), _cpu_s()
    truth = write_study(raw, deviations.slots, protocol, SEED, _demo_effects(), pot_duration_s=FULL.pot_duration_s,
                        pot_every=FULL.pot_every, **extra)
    seconds, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    _note_unplanned(truth.sheet_path, deviations.unplanned)
    return seconds, cpu, sum(t.n_data_lines + 8 for t in truth.pot_truths.values()), plan


def read_back(raw: Path) -> tuple[float, int]:
    """Every pot log read by the ingest's reader in this process; returns (seconds, lines)."""
    from hopstudy.ingest.stringpot import read_pot_log

    paths = sorted((raw / "pot").glob("*.pot"))
    read_pot_log(paths[0].read_bytes()[:2000].rsplit(b"\n", 1)[0] + b"\n")  # kernels loaded before timing
    t0 = time.perf_counter()
    lines = 0
    for p in paths:
        log = read_pot_log(p.read_bytes(), p)
        lines += log.lines_total
    return time.perf_counter() - t0, lines


def ingest_stage(raw: Path, tmp: Path, plan) -> float:
    """The demo's `ingest` stage on the whole written study, into a new warehouse holding its plan."""
    from hopstudy.ingest_stage import ingest_paths
    from hopstudy.pipeline import open_warehouse
    from hopstudy.plan import store_plan
    from hopstudy.protocol import load_protocol

    protocol = load_protocol(PROTOCOL)
    with open_warehouse(tmp / "bench.duckdb", create=True) as wh:
        store_plan(wh, protocol, plan, str(PROTOCOL))
        t0 = time.perf_counter()
        ingest_paths(wh, [raw], protocol=protocol)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", default="", help="comma-separated worker counts (default: every core)")
    ap.add_argument("--repeat", type=int, default=5, help="runs of the one-log measurement")
    ap.add_argument("--ingest", action="store_true", help="also time the ingest stage on the whole study")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    counts = [int(w) for w in args.workers.split(",") if w] or [None]
    print(_load())
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        rate_one = one_log(tmp, args.repeat)
        raw = tmp / "raw"
        written = {}
        for workers in counts:
            shutil.rmtree(raw, ignore_errors=True)
            seconds, cpu, lines, plan = demo_study(raw, workers)
            written[workers] = seconds
            label = f"{workers or 'all'} worker{'s' if workers != 1 else ''}"
            print(f"demo study write ({label:>9s})       {seconds:8.2f} s   {lines / seconds / 1e6:6.2f} M pot lines/s"
                  f"  CPU {cpu:6.2f} s  [{_load()}]")
        read_s, read_lines = read_back(raw)
        rate_read = read_lines / read_s
        print(f"read_pot_log, every pot log, one core {read_s:8.2f} s   {rate_read / 1e6:6.2f} M lines/s  [{_load()}]")
        best_write = min(written.values())
        print(f"ratio: one-log write / read, one core each        {rate_one / rate_read:5.2f}")
        print(f"ratio: whole read (one core) / whole write (best) {read_s / best_write:5.2f}")
        if args.ingest:
            ingest_s = ingest_stage(raw, tmp, plan)
            print(f"ingest stage on the whole study       {ingest_s:8.2f} s  [{_load()}]")
            print(f"ratio: ingest / whole write (best)                {ingest_s / best_write:5.2f}")


if __name__ == "__main__":
    main()
