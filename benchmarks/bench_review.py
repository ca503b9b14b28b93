"""Bulk review decisions on a study-sized queue (target: the store part under 1 s for 7,500 jumps).

    python benchmarks/bench_review.py                  # 300 experiments x 25 jumps
    python benchmarks/bench_review.py --experiments 600
    python benchmarks/bench_review.py --warehouse WHOLE_STUDY.duckdb   # also the demo's review on it (copied)

Builds a warehouse holding only detections (300 experiments of 25 jumps, through the store's
`replace_detections`), then times: accepting every experiment by id in one call (`decide_many`,
one transaction: reading the ids, resolving names, one INSERT ... SELECT), the bulk insert alone,
resetting them all, the `jumps` view read back, and the same accept through the real CLI
(`hopstudy review --accept D01-E01 --accept ...`, a subprocess, start-up included). With a whole
study's warehouse (copied, its decisions cleared): the demo's automatic review stage on its jumps
(accept the unflagged, reject the flagged with their flags as the reason) and `hopstudy review
--accept-unflagged` through the CLI. Target for each: under 1 s.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from whole_study import load_average, whole_study_copy

from hopstudy.review.decisions import decide_many
from hopstudy.store import jumps_sql
from hopstudy.store.db import Warehouse


def _detections(experiment_id: str, n: int, k: int) -> pd.DataFrame:
    idx = np.arange(1, n + 1)
    t = idx * 9.0
    frame = pd.DataFrame({
        "jump_id": [f"{experiment_id}/{i}" for i in idx], "experiment_id": experiment_id, "jump_index": idx,
        "source_sha256": f"{k:064x}", "signal_sha256": [f"{k:032x}{i:032x}" for i in idx], "segment": 0,
        "first_line_no": idx * 9000, "last_line_no": idx * 9000 + 500, "n_window_samples": 500,
        "t_release_s": t, "t_touchdown_s": t + 0.1, "t_bottom_s": t + 0.15, "t_liftoff_s": t + 0.2,
        "t_apex_s": t + 0.32, "t_catch_s": t + 0.4, "release_m": 0.368, "touchdown_m": 0.32, "bottom_m": 0.28,
        "liftoff_m": 0.31, "apex_m": 0.385, "flight_s": 0.25, "stance_s": 0.1, "touchdown_speed_m_per_s": 0.93,
        "rise_m": 0.075, "ballistic_rise_m": 0.0766, "apex_fit_rms_m": 0.0002,
        "auto_flags": ["dropped_packets" if i == 3 else "" for i in idx], "expected_jumps": n, "note": None,
        "segmentation_key": "bench",
    })
    return frame


def build(path: Path, experiments: int, jumps: int) -> list[str]:
    ids = [f"D{k // 12 + 1:02d}-E{k % 12 + 1:02d}" for k in range(experiments)]
    with Warehouse.open(path) as wh:
        for k, e in enumerate(ids):
            jumps_sql.replace_detections(wh, [f"{k:064x}"], _detections(e, jumps, k))
    return ids


def best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _undecided_copy(tmp: Path, warehouse: Path, name: str) -> Path:
    path = whole_study_copy(tmp, warehouse).rename(tmp / name)
    with Warehouse.open(path) as wh:
        wh.con.execute("DELETE FROM review_decisions")
        wh.con.execute("CHECKPOINT")
    return path


def whole_study(warehouse: Path) -> int:
    """The demo's automatic review and `--accept-unflagged` on a whole study's jumps, decisions cleared first."""
    from hopstudy.demo import _review

    with tempfile.TemporaryDirectory(prefix="bench-review-") as tmp:
        demo_path = _undecided_copy(Path(tmp), warehouse, "demo-review.duckdb")
        with Warehouse.open(demo_path) as wh:
            t0 = time.perf_counter()
            accepted, rejected = _review(wh)
            demo_s = time.perf_counter() - t0
        cli_path = _undecided_copy(Path(tmp), warehouse, "cli-review.duckdb")
        cmd = [sys.executable, "-m", "hopstudy", "review", "--warehouse", str(cli_path), "--by", "bench",
               "--accept-unflagged"]
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        cli_s = time.perf_counter() - t0
        if done.returncode != 0:
            print(done.stderr, file=sys.stderr)
            return 1
    print(f"whole study: {accepted + rejected} jumps; {load_average()}")
    print(f"the demo's automatic review ({accepted} accepted, {rejected} rejected): {demo_s * 1000:.0f} ms"
          f" (target < 1 s: {'met' if demo_s < 1 else 'NOT met'})")
    print(f"the real CLI, --accept-unflagged (process start included):  {cli_s * 1000:.0f} ms"
          f" ({done.stdout.strip()})")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiments", type=int, default=300)
    ap.add_argument("--jumps", type=int, default=25)
    ap.add_argument("--warehouse", type=Path, default=None, help="a whole study's warehouse (copied)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "review.duckdb"
        ids = build(path, args.experiments, args.jumps)
        n = len(ids) * args.jumps
        with Warehouse.open(path) as wh:
            accept_s = best(lambda: decide_many(wh, "accepted", ids, "bench"))
            reset_s = best(lambda: decide_many(wh, "reset", ids, "bench"))
            insert_s = best(lambda: jumps_sql.decide_in_bulk(wh, [], ids, "accepted", None, "bench", "manual",
                                                             pd.Timestamp.now(tz="UTC")))
            state_s = best(lambda: jumps_sql.review_ids(wh))
            view = wh.query_df("SELECT decision, count(*) AS n FROM jumps GROUP BY ALL")
            n_decisions = wh.con.execute("SELECT count(*) FROM review_decisions").fetchone()[0]
        cmd = [sys.executable, "-m", "hopstudy", "review", "--warehouse", str(path), "--by", "bench"]
        for e in ids:
            cmd += ["--reject", e]
        t0 = time.perf_counter()
        done = subprocess.run(cmd + ["--reason", "bench"], capture_output=True, text=True, check=False)
        cli_s = time.perf_counter() - t0
        if done.returncode != 0:
            print(done.stderr, file=sys.stderr)
            return 1
    print(f"{len(ids)} experiments, {n} jumps; {n_decisions} decision rows after the runs")
    print(f"accept every experiment by id (decide_many, one transaction): {accept_s * 1000:.0f} ms")
    print(f"reset them all back to pending:                              {reset_s * 1000:.0f} ms")
    print(f"  of which the store's one INSERT ... SELECT of {n} rows:    {insert_s * 1000:.0f} ms")
    print(f"  and reading the ids to resolve names:                      {state_s * 1000:.0f} ms")
    print(f"the real CLI, --reject x {len(ids)} (process start included):      {cli_s * 1000:.0f} ms")
    print("jumps view:", dict(zip(view.decision, view.n)))
    print(f"target: 7,500 jumps decided in under 1 s: {'met' if accept_s < 1 else 'NOT met'}; {load_average()}")
    return whole_study(args.warehouse) if args.warehouse is not None else 0


if __name__ == "__main__":
    sys.exit(main())
