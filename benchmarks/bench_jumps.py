"""Jump segmentation speed (target >= 20 million samples/s), beside a plain per-sample Python scan; and
the whole study's jumps stage (target: within 1x of DuckDB's read_csv of the same pot logs).

    python benchmarks/bench_jumps.py            # 4 generated 12-minute logs (2.9 M samples)
    python benchmarks/bench_jumps.py --logs 10
    python benchmarks/bench_jumps.py --warehouse WHOLE_STUDY.duckdb   # copied, never written to
    python benchmarks/bench_jumps.py --study    # the same on a demo study made first (minutes)

Prints: `segment_jumps` on arrays (best of several runs), the whole `segment_all` stage on a
warehouse (read samples, segment, hash windows, write detections), and a straightforward
per-sample Python loop that only finds each stance's lowest point and the following highest point
(the baseline, measured in the same run on one log). With a whole study: `segment_all` on all its
current pot logs, alternating with DuckDB's own `read_csv` loading the same pot-log files into a
table (the floor), each `--rounds` times, and the load average.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from whole_study import current_pot_paths, duckdb_csv_floor, load_average, whole_study_copy

from hopstudy.ingest.stringpot import read_pot_log
from hopstudy.ingest_stage import ingest_paths
from hopstudy.jumps import segment_all, segment_jumps
from hopstudy.store.db import Warehouse
from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

MARK_COM_M = 0.42 - 0.05


def plain_loop(t: list[float], h: list[float], threshold: float) -> list[tuple[float, float]]:
    """Baseline: one pass, per sample, keeping the lowest point below the threshold and then the
    highest point until the trace dips again."""
    out = []
    low, low_t, high, high_t, state = 1e9, 0.0, -1e9, 0.0, 0
    for ti, hi in zip(t, h):
        if state == 0 and hi < threshold:
            state, low, low_t = 1, hi, ti
        elif state == 1:
            if hi < low:
                low, low_t = hi, ti
            elif hi > threshold:
                state, high, high_t = 2, hi, ti
        elif state == 2:
            if hi > high:
                high, high_t = hi, ti
            elif ti - high_t > 0.2:
                out.append((low_t, high))
                state = 0
    return out


def whole_study(warehouse: Path | None, rounds: int) -> None:
    """`segment_all` on a whole study beside DuckDB's read_csv of its pot logs, alternating, same run."""
    with tempfile.TemporaryDirectory(prefix="bench-jumps-") as tmp:
        path = whole_study_copy(Path(tmp), warehouse)
        pots = current_pot_paths(path)
        stage, floor = [], []
        for k in range(rounds):
            floor_s, rows = duckdb_csv_floor(pots)
            floor.append(floor_s)
            with Warehouse.open(path) as wh:
                t0, c0 = time.perf_counter(), time.process_time()
                report = segment_all(wh, everything=True)
                stage.append(time.perf_counter() - t0)
                cpu_s = time.process_time() - c0
            print(f"round {k + 1}: DuckDB read_csv {floor_s:.2f} s ({rows:,} rows); segment_all {stage[-1]:.2f} s"
                  f" (CPU {cpu_s:.2f} s); {load_average()}", flush=True)
    best, floor_best = min(stage), min(floor)
    print(f"whole study: {report.n_logs} pot logs, {report.n_samples:,} samples, {report.n_jumps} jumps"
          f" ({report.n_flagged} flagged)")
    print(f"segment_all (read from the warehouse, segment, hash, write): best {best:.2f} s"
          f" -> {report.n_samples / best / 1e6:.1f} M samples/s end to end")
    print(f"DuckDB read_csv of the same {len(pots)} pot logs into a table (floor): best {floor_best:.2f} s")
    print(f"segment_all / floor = {best / floor_best:.2f}x (target <= 1x: {'met' if best <= floor_best else 'NOT met'})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--warehouse", type=Path, default=None, help="a whole study's warehouse (copied)")
    ap.add_argument("--study", action="store_true", help="make a demo study and measure on it")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    if args.warehouse is not None or args.study:
        whole_study(args.warehouse, args.rounds)
        return
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for k in range(args.logs):
            p = Path(tmp) / f"D01-E{k + 1:02d}.log"
            write_pot_log(p, f"D01-E{k + 1:02d}", apex_com_m=parametric_apex_com_m(25, k), seed=k,
                          damage=PotDamage(drops_in_jumps=(3,), drops_outside=2))
            paths.append(p)
        logs = [read_pot_log(p.read_bytes()) for p in paths]
        n = sum(log.n_samples for log in logs)

        def run_all() -> int:
            found = 0
            for log in logs:
                res = segment_jumps(log.t_s, log.com_m, release_mark_m=MARK_COM_M, segment=log.segment,
                                    gap_t_before_s=log.gap_t_before_s, gap_t_after_s=log.gap_t_after_s,
                                    gap_damaged_lines=log.gap_damaged_lines)
                found += res.n_jumps
            return found

        found = run_all()
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            run_all()
            times.append(time.perf_counter() - t0)
        best, median = min(times), float(np.median(times))
        rate = n / best

        t_list, h_list = logs[0].t_s.tolist(), logs[0].com_m.tolist()
        t0 = time.perf_counter()
        plain = plain_loop(t_list, h_list, MARK_COM_M - 0.06)
        base_s = time.perf_counter() - t0
        base_rate = len(t_list) / base_s

        wh = Warehouse.open(Path(tmp) / "wh.duckdb")
        ingest_paths(wh, paths, kind="pot")
        segment_all(wh, everything=True)
        t0 = time.perf_counter()
        report = segment_all(wh, everything=True)
        stage_s = time.perf_counter() - t0
        wh.close()

    print(f"samples: {n:,} in {args.logs} logs; jumps found: {found} (expected {25 * args.logs})")
    print(f"segment_jumps: best {best * 1e3:.1f} ms, median {median * 1e3:.1f} ms"
          f" -> {rate / 1e6:.1f} M samples/s (target >= 20)")
    print(f"baseline plain Python loop (lowest/highest only, {len(plain)} dips): {base_rate / 1e6:.2f} M samples/s;"
          f" segment_jumps is {rate / base_rate:.0f}x faster")
    print(f"segment_all stage (read, segment, hash, write): {stage_s:.2f} s for {report.n_samples:,} samples"
          f" -> {report.n_samples / stage_s / 1e6:.1f} M samples/s end to end")


if __name__ == "__main__":
    main()
