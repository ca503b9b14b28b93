"""Pot-log and whole-study ingest speed and peak memory, beside pandas.read_csv + insert in the same run.

    python benchmarks/bench_ingest.py                 # one 720,000-line log
    python benchmarks/bench_ingest.py --study         # also a 300-experiment study (minutes, ~4 GB of raw logs)
    python benchmarks/bench_ingest.py --study --raw DIR   # reuse (or create) the study's raw files in DIR

Each measurement runs in a fresh subprocess so its peak RSS is its own. Targets (system.md):
>= 2 M lines/s, one log < 0.5 s, a 300-experiment study < 3 min and < 1 GiB.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROTOCOL = ROOT / "protocols" / "roberts-koditschek-2021.toml"


def _worker(mode: str, db: str, paths: list[str]) -> None:
    """Ingest `paths` into a new warehouse with hopstudy or with pandas; print timing as JSON."""
    from hopstudy.store.db import Warehouse

    wh = Warehouse.open(db)
    if mode == "hopstudy":
        from hopstudy.ingest.stringpot import read_pot_log
        from hopstudy.ingest_stage import ingest_paths

        warm = (b"# hopstudy-stringpot 1\n# rate_hz: 1000\n# counts_per_m: 6826.67\n# zero_counts: 0\n"
                b"# com_offset_m: -0.05\nseq,t_ms,counts,mode\n0,0,2867,0\n1,1,2867,0\n")
        read_pot_log(warm)  # compiled kernels loaded before timing
        t0 = time.perf_counter()
        report = ingest_paths(wh, [Path(p) for p in paths])
        elapsed = time.perf_counter() - t0
        lines = sum(f.lines_total for f in report.files if f.kind == "pot")
    else:
        import pandas as pd

        wh.con.execute("CREATE TABLE baseline_samples (seq INTEGER, t_ms BIGINT, counts INTEGER, mode SMALLINT)")
        t0 = time.perf_counter()
        lines = 0
        for p in paths:
            if not p.endswith(".pot"):
                continue
            frame = pd.read_csv(p, comment="#", on_bad_lines="skip", encoding="latin-1")
            frame = frame.apply(pd.to_numeric, errors="coerce").dropna()
            with wh.transaction() as con:
                con.register("frame", frame)
                con.execute("INSERT INTO baseline_samples SELECT * FROM frame")
                con.unregister("frame")
            lines += len(frame)
        elapsed = time.perf_counter() - t0
    wh.close()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"seconds": elapsed, "lines": lines, "peak_rss_bytes": peak}))


def _measure(mode: str, db: Path, paths: list[Path]) -> dict:
    res = subprocess.run([sys.executable, __file__, "--worker", mode, str(db), *map(str, paths)],
                         capture_output=True, text=True, cwd=ROOT, check=False)
    if res.returncode:
        raise SystemExit(res.stderr)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _row(name: str, m: dict) -> str:
    return (f"{name:28s} {m['seconds']:8.3f} s  {m['lines'] / m['seconds'] / 1e6:7.2f} M lines/s"
            f"  peak RSS {m['peak_rss_bytes'] / 2**20:7.0f} MiB")


def one_log(tmp: Path) -> None:
    from hopstudy.synth.potlog import PotDamage, parametric_apex_com_m, write_pot_log

    log = tmp / "D01-E01.pot"
    truth = write_pot_log(log, "D01-E01", apex_com_m=parametric_apex_com_m(25, 1), seed=1, duration_s=720.0,
                          damage=PotDamage(drops_outside=3, merged_lines=2, non_ascii_lines=2, reboot_at_s=400.0))
    print(f"one pot log: {truth.n_data_lines + 8:,} lines, {log.stat().st_size / 2**20:.1f} MiB")
    hop = min((_measure("hopstudy", tmp / f"h{i}.duckdb", [log]) for i in range(3)), key=lambda m: m["seconds"])
    pdm = _measure("pandas", tmp / "p.duckdb", [log])
    print(_row("hopstudy ingest (best of 3)", hop))
    print(_row("pandas.read_csv + insert", pdm))
    print(f"speed-up {pdm['seconds'] / hop['seconds']:.1f}x; target >= 2 M lines/s and < 0.5 s:"
          f" {'met' if hop['seconds'] < 0.5 and hop['lines'] / hop['seconds'] >= 2e6 else 'NOT met'}")


def study(raw: Path, tmp: Path) -> None:
    from hopstudy.plan import make_plan, store_plan
    from hopstudy.protocol import load_protocol
    from hopstudy.store.db import Warehouse
    from hopstudy.synth.study import write_study

    protocol = load_protocol(PROTOCOL)
    plan = make_plan(protocol, 25, 12, "auto", 1)
    if not (raw / "sheet.csv").exists():
        t0 = time.perf_counter()
        write_study(raw, plan, protocol, seed=1, pot_duration_s=720.0)
        print(f"wrote the study in {time.perf_counter() - t0:.0f} s")
    pots = sorted((raw / "pot").glob("*.pot"))
    size = sum(p.stat().st_size for p in raw.rglob("*") if p.is_file())
    print(f"study: {len(plan.slots)} experiments, {len(pots)} pot logs, {size / 2**30:.2f} GiB of raw files")
    db = tmp / "study.duckdb"
    with Warehouse.open(db) as wh:
        store_plan(wh, protocol, plan)
    hop = _measure("hopstudy", db, [raw / "sheet.csv", raw / "passive.csv"])
    pdm = _measure("pandas", tmp / "study-pandas.duckdb", pots)
    print(_row("hopstudy whole-study ingest", hop))
    print(_row("pandas.read_csv + insert (pots)", pdm))
    print(f"speed-up {pdm['seconds'] / hop['seconds']:.1f}x; target < 180 s and < 1 GiB:"
          f" {'met' if hop['seconds'] < 180 and hop['peak_rss_bytes'] < 2**30 else 'NOT met'}")


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        _worker(sys.argv[2], sys.argv[3], sys.argv[4:])
        return
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--study", action="store_true", help="also ingest a 300-experiment study of full-length logs")
    ap.add_argument("--raw", type=Path, help="folder for the study's raw files (kept, reused when present)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        one_log(tmp)
        if args.study:
            study(args.raw or tmp / "raw", tmp)


if __name__ == "__main__":
    main()
