"""Timing of `analyze` + the report on a whole study (300 experiments of 25 jumps).

Targets: system.md, analyze + HTML report < 10 s and PDF < 30 s; issue 16, the HTML report < 2 s and
the PDF < 6 s on the whole study. The baseline, measured in the same run, is the bare minimum a
report needs: reading every result table and printing it with pandas' `to_html` (no figures, no
layout), so the ratio shows what the figures and the page cost. CPU seconds and the load average are
printed beside the wall-clock figures (the machine may be shared).

Usage: python benchmarks/bench_report.py [--warehouse WHOLE_STUDY.duckdb] [--repeat 3]
Without --warehouse, a whole study is made first with `hopstudy demo` in a temporary folder (a few
minutes). A given warehouse is copied, never written to.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from whole_study import load_average, whole_study_copy


def _baseline(wh) -> float:
    from hopstudy.report.content import ANALYSIS_TABLES
    from hopstudy.store import report_sql

    t0 = time.perf_counter()
    known = wh.relations()
    parts = []
    for name in ANALYSIS_TABLES:
        df = report_sql.read_relation(wh, name, known)
        if df is not None:
            parts.append(df.to_html())
    raw = report_sql.raw_files(wh, known)
    parts.append(raw.to_html())
    "".join(parts)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warehouse", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    from hopstudy.analysis import analyze
    from hopstudy.report import build_report
    from hopstudy.store import Warehouse

    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmpdir:
        tmp = Path(tmpdir)
        path = whole_study_copy(tmp, args.warehouse)
        with Warehouse.open(path) as wh:
            n_exp = wh.con.execute("SELECT count(*) FROM experiments").fetchone()[0]
            n_jumps = wh.con.execute("SELECT count(*) FROM jumps").fetchone()[0]
            n_files = wh.con.execute("SELECT count(*) FROM raw_files").fetchone()[0]
            print(f"study: {n_exp} experiments, {n_jumps} jumps, {n_files} raw files")
            build_report(wh, formats="html", out_dir=tmp / "warm")  # imports and numba cache, once
            t_an, t_html, t_pdf, t_base, cpu_html, cpu_pdf = [], [], [], [], [], []
            for i in range(args.repeat):
                t0 = time.perf_counter()
                analyze(wh)
                t_an.append(time.perf_counter() - t0)
                c0 = time.process_time()
                r = build_report(wh, formats="html", out_dir=tmp / f"r{i}")
                cpu_html.append(time.process_time() - c0)
                t_html.append(r.html_s)
                c0 = time.process_time()
                r = build_report(wh, formats="pdf", out_dir=tmp / f"r{i}")
                cpu_pdf.append(time.process_time() - c0)
                t_pdf.append(r.pdf_s + r.html_s)
                t_base.append(_baseline(wh))
            size_html = (tmp / "r0" / next(p.name for p in (tmp / "r0").glob("*.html"))).stat().st_size
            size_pdf = (tmp / "r0" / next(p.name for p in (tmp / "r0").glob("*.pdf"))).stat().st_size
    an, html, pdf, base = (statistics.median(t) for t in (t_an, t_html, t_pdf, t_base))
    c_html, c_pdf = statistics.median(cpu_html), statistics.median(cpu_pdf)
    print(f"analyze                 {an:7.2f} s (median of {args.repeat})")
    print(f"report HTML             {html:7.2f} s  (CPU {c_html:.2f} s; {size_html / 1e6:.1f} MB)  target < 2 s: "
          f"{'ok' if html < 2 else 'MISSED'}")
    print(f"analyze + HTML          {an + html:7.2f} s  target < 10 s: {'ok' if an + html < 10 else 'MISSED'}")
    print(f"report PDF (incl. HTML) {pdf:7.2f} s  (CPU {c_pdf:.2f} s; {size_pdf / 1e6:.1f} MB)  target < 6 s: "
          f"{'ok' if pdf < 6 else 'MISSED'}; < 30 s: {'ok' if pdf < 30 else 'MISSED'}")
    print(f"baseline (tables to_html, no figures) {base:7.3f} s; HTML report / baseline = {html / base:.0f}x")
    print(load_average())


if __name__ == "__main__":
    main()
