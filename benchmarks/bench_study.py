"""The whole demo study at machine speed: each stage's time beside DuckDB's own CSV floor, and peak memory.

    python benchmarks/bench_study.py                  # the paper's demo, seed 2025 (minutes)
    python benchmarks/bench_study.py --small          # the small demo (a quick check of the script)
    python benchmarks/bench_study.py --dir DIR        # keep the demo's files in DIR

In one run: `hopstudy demo` in a fresh process (its own stage timings, its peak memory); then the
floor, DuckDB's `read_csv` loading the same demo's pot logs into a table of a new warehouse file in a
fresh process (the statement timed); then the ingest alone (plan and ingest of the demo's raw files
into a new warehouse) in a fresh process, for its time and peak memory. Targets (issue 16): the
generator writes at least as fast as the ingest reads; ingest <= 1.5x the floor, under 1 GiB;
segmentation <= 1x the floor; review of the whole study < 1 s; the report (HTML and PDF together
here; `bench_report.py` times each) < 8 s; the whole demo <= 4x the floor.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}

DEMO = """
import json, resource, sys
from hopstudy.demo import run_demo
r = run_demo(sys.argv[1], seed=int(sys.argv[2]), size=sys.argv[3], progress=False)
print(json.dumps({"timings_s": r.timings_s, "raw_dir": str(r.raw_dir), "summary": list(r.summary),
                  "n_jumps": r.n_jumps, "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

FLOOR = """
import glob, json, resource, sys, time
import duckdb
files = sorted(glob.glob(sys.argv[1] + "/pot/*"))
con = duckdb.connect(sys.argv[2])
t0 = time.perf_counter()
con.execute("CREATE TABLE pot AS SELECT * FROM read_csv(?, comment='#', header=true,"
            " columns={'seq': 'INTEGER', 't_ms': 'BIGINT', 'counts': 'INTEGER', 'mode': 'SMALLINT'},"
            " ignore_errors=true, filename=true)", [files])
con.execute("CHECKPOINT")
dt = time.perf_counter() - t0
n = con.execute("SELECT count(*) FROM pot").fetchone()[0]
print(json.dumps({"seconds": dt, "rows": n, "files": len(files),
                  "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

INGEST = """
import json, resource, sys, time
from pathlib import Path
from hopstudy.demo import FULL, SMALL, find_protocol
from hopstudy.ingest_stage import ingest_paths
from hopstudy.pipeline import open_warehouse
from hopstudy.plan import plan_study
from hopstudy.protocol import load_protocol
shape = FULL if sys.argv[4] == "full" else SMALL
path = find_protocol(Path(sys.argv[1]))
protocol = load_protocol(path)
if shape.min_per_condition is not None:
    schedule = protocol.schedule.model_copy(update={"min_experiments_per_condition": shape.min_per_condition})
    protocol = protocol.model_copy(update={"schedule": schedule})
with open_warehouse(sys.argv[2], create=True) as wh:
    plan_study(wh, protocol, shape.days, shape.per_day, "auto", int(sys.argv[5]),
               out_dir=Path(sys.argv[2]).parent / "sheets", source_path=path)
    t0 = time.perf_counter()
    report = ingest_paths(wh, [sys.argv[3]], protocol=protocol)
    dt = time.perf_counter() - t0
print(json.dumps({"seconds": dt, "files": len(report.files),
                  "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def child(code: str, *args: str) -> dict:
    """Run `code` in a fresh Python process and return the JSON it prints last."""
    proc = subprocess.run([sys.executable, "-c", code, *args], env=ENV, capture_output=True, text=True, check=False)
    if proc.returncode:
        raise SystemExit(f"benchmark step failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def line(name: str, seconds: float, floor: float, target: str, met: bool) -> str:
    return (f"{name:28s} {seconds:8.1f} s   {seconds / floor:6.2f}x floor   target {target:22s}"
            f" {'met' if met else 'NOT met'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=2025)
    ap.add_argument("--small", action="store_true", help="the small demo (48 experiments, 8 pot logs)")
    ap.add_argument("--dir", type=Path, help="where the demo's files go (default: a temporary folder)")
    args = ap.parse_args()
    size = "small" if args.small else "full"
    with tempfile.TemporaryDirectory(prefix="hopstudy-bench-study-") as name:
        work = args.dir or Path(name) / "demo"
        work.mkdir(parents=True, exist_ok=True)
        print(f"{os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.1f}; demo ({size}, seed {args.seed}) ...",
              flush=True)
        demo = child(DEMO, str(work), str(args.seed), size)
        raw = demo["raw_dir"]
        floor = child(FLOOR, raw, str(Path(name) / "floor.duckdb"))
        alone = child(INGEST, str(work), str(Path(name) / "ingest" / "study.duckdb"), raw, size, str(args.seed))
        t = demo["timings_s"]
        f = floor["seconds"]
        total = sum(t.values())
        print(f"floor: DuckDB read_csv of {floor['files']} pot logs ({floor['rows']:,} rows) into a table:"
              f" {f:.1f} s (peak {floor['peak_mib']:.0f} MiB); load average {os.getloadavg()[0]:.1f}")
        rows = [
            ("write (synthetic study)", t["synth"], f"<= ingest ({t['ingest']:.1f} s)", t["synth"] <= t["ingest"]),
            ("ingest", t["ingest"], "<= 1.5x floor", t["ingest"] <= 1.5 * f),
            ("ingest alone (fresh process)", alone["seconds"], "<= 1.5x floor, < 1 GiB",
             alone["seconds"] <= 1.5 * f and alone["peak_mib"] < 1024),
            ("segment (jumps)", t["jumps"], "<= 1x floor", t["jumps"] <= f),
            ("review (whole study)", t["review"], "< 1 s", t["review"] < 1.0),
            ("simulate (predict + sweep)", t["predict"], "(bench_sim.py: per jump)", True),
            ("analyse", t["analyze"], "-", True),
            ("report (HTML + PDF)", t["report"], "< 8 s (2 s + 6 s)", t["report"] < 8.0),
            ("whole demo", total, "<= 4x floor", total <= 4 * f),
        ]
        for name_, seconds, target, met in rows:
            print(line(name_, seconds, f, target, met))
        print(f"peak memory: demo process {demo['peak_mib']:.0f} MiB, ingest alone {alone['peak_mib']:.0f} MiB"
              f" ({alone['files']} files)")
        print("demo summary:")
        for s in demo["summary"]:
            print(f"  {s}")


if __name__ == "__main__":
    main()
