"""Whole-process time of the commands a lab runs dozens of times a day, beside a baseline process.

    python benchmarks/bench_cli.py                  # best of 5 each; the Python loop runs once
    python benchmarks/bench_cli.py --repeat 3 --loop-repeat 0   # quicker; skip the slow Python loop

Every figure is a fresh `python -m hopstudy ...` process from start to exit (imports, opening the
warehouse, the work, printing), best of --repeat, beside a baseline process measured in the same run,
with bytecode caches written as Python writes them by default (PYTHONDONTWRITEBYTECODE is dropped):

- `--help`, `status`, `sql`: a process of Python + DuckDB opening the same warehouse read-only and
  counting a table. Targets: --help <= 2.5x, status <= 3x, sql <= 2.5x.
- `ingest` of a 700,000-line pot log into an empty (migrated) warehouse: a process that only runs
  `pandas.read_csv` on the same file. Target: no slower (ratio <= 1).
- `sweep` of the paper's 20 reference jumps (the AD conditions: 2 feet x 2 stiffnesses x 5 AD
  coefficients, dt = 1e-6 s): a process running the plain-Python loop of the same model
  (tests/sim_oracle.py) over the same 20 points. Target: the sweep >= 100x faster.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROTOCOL = ROOT / "protocols" / "roberts-koditschek-2021.toml"
# Python's default of writing bytecode caches, as on a lab's machine: with PYTHONDONTWRITEBYTECODE set
# (some shells and containers set it) every hopstudy module would be compiled again at each start, while
# the baselines' libraries in site-packages were compiled once by pip.
ENV = {**{k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"},
       "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
COUNT = ("import sys, duckdb\n"
         "con = duckdb.connect(sys.argv[1], read_only=True)\n"
         "print(con.execute('SELECT count(*) FROM experiments').fetchone()[0])\n")
READ_CSV = "import sys, pandas\nprint(len(pandas.read_csv(sys.argv[1], comment='#', encoding='latin-1')))\n"
NUMBA_FLOOR = ("import numpy as np\n"
               "from hopstudy.sim import kernel\n"
               "kernel.jump_batch(np.array([[0.038, 835.36, 0.0, 1.0, 1.0, -1.0, 1e-6, 1e-3]]), False)\n")
COMPILED_FLOOR = ("import numpy as np\n"
                  "from hopstudy.sim import compiled\n"
                  "compiled.jump_batch(build=False)(np.array([[0.038, 835.36, 0.0, 1.0, 1.0, -1.0, 1e-6, 1e-3]]), False)\n")
LOOP = ("import csv, sys, sim_oracle\n"
        "rows = list(csv.DictReader(open(sys.argv[1])))\n"
        "out = [sim_oracle.simulate(float(r['foot_radius_m']), float(r['extension_stiffness_n_per_m']),\n"
        "                           float(r['ad_coefficient_kg_per_s'])) for r in rows]\n"
        "print(len(out))\n")


def run(args: list[str], cwd: Path, before=None) -> float:
    """Seconds of one process from start to exit (`before()` runs first, untimed)."""
    if before is not None:
        before()
    t0 = time.perf_counter()
    proc = subprocess.run(args, cwd=cwd, env=ENV, capture_output=True, text=True, check=False)
    elapsed = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(f"{' '.join(args)} failed:\n{proc.stderr[-2000:]}")
    return elapsed


def best(args: list[str], cwd: Path, repeat: int, before=None) -> float:
    return min(run(args, cwd, before) for _ in range(repeat))


def hopstudy(*args: str) -> list[str]:
    return [sys.executable, "-m", "hopstudy", *args]


def make_warehouse(tmp: Path) -> Path:
    """A warehouse with a plan, a 300-experiment study's sheet, charger logs, passive draw and a few pot logs."""
    sys.path.insert(0, str(ROOT))
    from hopstudy.ingest_stage import ingest_paths
    from hopstudy.pipeline import open_warehouse
    from hopstudy.plan import make_plan, store_plan
    from hopstudy.protocol import load_protocol
    from hopstudy.synth.study import write_study

    protocol = load_protocol(PROTOCOL)
    plan = make_plan(protocol, 25, 12, "auto", 3)
    study = write_study(tmp / "raw", plan, protocol, seed=3, pot_duration_s=30.0, pot_jumps=3, pot_every=50)
    path = tmp / "study.duckdb"
    with open_warehouse(path, create=True) as wh:
        store_plan(wh, protocol, plan, str(PROTOCOL))
        ingest_paths(wh, [study.sheet_path, study.passive_path])
    return path


def empty_warehouse(tmp: Path) -> Path:
    from hopstudy.pipeline import open_warehouse

    path = tmp / "empty.duckdb"
    open_warehouse(path, create=True).close()
    return path


def reference_grid(tmp: Path) -> Path:
    """The paper's 20 AD conditions as a sweep grid CSV."""
    from hopstudy.protocol import load_protocol

    rows = [c for c in load_protocol(PROTOCOL).conditions() if c.controller == "AD"]
    path = tmp / "reference-20.csv"
    path.write_text("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n" + "".join(
        f"{c.foot_radius_m!r},{c.extension_stiffness_n_per_m!r},{c.ad_coefficient_kg_per_s!r}\n" for c in rows))
    return path


def line(name: str, seconds: float, baseline: float, target: str, met: bool, ratio: float | None = None) -> str:
    """One command's figure: its time, the baseline's, the ratio (the command's time over the baseline's
    unless given) and whether the target is met."""
    ratio = seconds / baseline if ratio is None else ratio
    return (f"{name:34s} {seconds:8.3f} s   baseline {baseline:8.3f} s   ratio {ratio:7.2f}"
            f"   target {target:10s} {'met' if met else 'NOT met'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="best of this many processes per command (default 5)")
    ap.add_argument("--loop-repeat", type=int, default=1,
                    help="runs of the plain-Python 20-jump loop (minutes each; 0 skips the sweep comparison)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory(prefix="hopstudy-bench-cli-") as name:
        tmp = Path(name)
        print("setting up a warehouse, a 700,000-line pot log and the 20-jump grid ...", flush=True)
        wh = make_warehouse(tmp)
        empty = empty_warehouse(tmp)
        from hopstudy.synth.potlog import parametric_apex_com_m, write_pot_log

        log = tmp / "D01-E01.pot"
        truth = write_pot_log(log, "D01-E01", apex_com_m=parametric_apex_com_m(25, 1), seed=1, duration_s=700.0)
        grid = reference_grid(tmp)
        run(hopstudy("sweep", str(grid), "--no-store"), tmp)  # compiled kernels (JIT cache, the compiled module) built before timing
        shutil.copy(empty, tmp / "warm.duckdb")
        run(hopstudy("ingest", str(log), "--warehouse", str(tmp / "warm.duckdb")), tmp)

        n = args.repeat
        print(f"best of {n} whole processes; {os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.1f}")
        base = best([sys.executable, "-c", COUNT, str(wh)], tmp, n)
        print(f"{'baseline: python + duckdb count':34s} {base:8.3f} s")
        t_help = best(hopstudy("--help"), tmp, n)
        print(line("hopstudy --help", t_help, base, "<= 2.5x", t_help <= 2.5 * base))
        t_status = best(hopstudy("status", "--warehouse", str(wh)), tmp, n)
        print(line("hopstudy status", t_status, base, "<= 3x", t_status <= 3 * base))
        t_sql = best(hopstudy("sql", "SELECT count(*) FROM experiments", "--warehouse", str(wh)), tmp, n)
        print(line("hopstudy sql", t_sql, base, "<= 2.5x", t_sql <= 2.5 * base))

        target = tmp / "ingest.duckdb"

        def fresh() -> None:
            for p in (target, target.with_name(target.name + ".wal")):
                p.unlink(missing_ok=True)
            shutil.copy(empty, target)

        t_csv = best([sys.executable, "-c", READ_CSV, str(log)], tmp, n)
        t_ingest = best(hopstudy("ingest", str(log), "--warehouse", str(target)), tmp, n, before=fresh)
        print(line(f"hopstudy ingest ({truth.n_data_lines + 8:,} lines)", t_ingest, t_csv, "<= 1x",
                   t_ingest <= t_csv) + "   (baseline: pandas.read_csv)")

        sweep_db = tmp / "sweep.duckdb"
        shutil.copy(empty, sweep_db)
        t_sweep = best(hopstudy("sweep", str(grid), "--out", str(tmp / "r.csv"), "--warehouse", str(sweep_db)), tmp, n)
        if args.loop_repeat > 0:
            t_loop = best([sys.executable, "-c", LOOP, str(grid)], tmp, args.loop_repeat)
            print(line("hopstudy sweep (20 jumps)", t_sweep, t_loop, ">= 100x", t_loop >= 100 * t_sweep,
                       ratio=t_loop / t_sweep) + "   (baseline: the Python loop; ratio = how many times faster)")
        else:
            print(f"{'hopstudy sweep (20 jumps)':34s} {t_sweep:8.3f} s   (Python loop skipped)")
        sweep_floors(tmp, grid, n)


def sweep_floors(tmp: Path, grid: Path, n: int) -> None:
    """Where a sweep process's time goes: processes that only start Python, import pandas, import
    numba and make the first call of a cached kernel (a 1 ms jump), or import numpy and make the first
    call of the compiled kernel (hopstudy.sim.compiled, built by the warm-up sweep), and the 20 jumps in
    a warm process."""
    from hopstudy.sim.sweep import read_grid, run_sweep

    t_python = best([sys.executable, "-c", "pass"], tmp, n)
    t_pandas = best([sys.executable, "-c", "import pandas"], tmp, n)
    t_numba = best([sys.executable, "-c", NUMBA_FLOOR], tmp, n)
    t_compiled = best([sys.executable, "-c", COMPILED_FLOOR], tmp, n)
    table = read_grid(grid)
    run_sweep(table, progress=False)
    t_sim = min(_timed(lambda: run_sweep(table, progress=False)) for _ in range(n))
    print(f"{'  of which, as processes:':34s} python {t_python:.3f} s, import pandas {t_pandas:.3f} s, "
          f"numba + first call of the cached kernel {t_numba:.3f} s, numpy + first call of the compiled "
          f"kernel {t_compiled:.3f} s; the 20 jumps warm {t_sim:.3f} s")


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
