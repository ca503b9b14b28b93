"""Timing of `analyze` on a whole study (300 experiments of 25 jumps; target: analyze < 3 s, and
analyze + HTML report < 10 s, see bench_report.py for the report).

The baseline, measured in the same run on the same rows, is the bare statistics with no tables: scipy's
f_oneway and ttest_ind (Student and Welch) for every comparison the tables make, and one statsmodels OLS
type II ANOVA and MixedLM fit. The ratio shows what the rest costs (reading and hashing the inputs, the
variance pre-test, effect-size and savings CIs with a 4000-sample bootstrap, power, writing the tables).

Usage: python benchmarks/bench_analyze.py [--warehouse WHOLE_STUDY.duckdb] [--repeat 5]
Without --warehouse, a whole study is made first with `hopstudy demo` in a temporary folder (a few
minutes). A given warehouse is copied, never written to.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path

from whole_study import whole_study_copy


def _baseline(wh, protocol) -> float:
    """The same comparisons as bare scipy / statsmodels calls on rows read once from the warehouse."""
    import numpy as np
    import statsmodels.formula.api as smf
    from scipy import stats as sps
    from statsmodels.stats.anova import anova_lm

    from hopstudy.store import stats_sql

    t0 = time.perf_counter()
    conds = {c.condition_id: c for c in protocol.conditions()}
    exps = stats_sql.load_experiments(wh, list(conds))
    exps = exps[exps["status"] == "ok"]
    jumps = stats_sql.load_jumps(wh, exps["experiment_id"].tolist())
    jumps = jumps[jumps["decision"] == "accepted"].merge(exps[["experiment_id", "condition_id"]])
    energy = {cid: g["joules_per_jump"].to_numpy(float) for cid, g in exps.groupby("condition_id")}
    apex = {cid: g["apex_m"].to_numpy(float) for cid, g in jumps.groupby("condition_id")}
    cells: dict = {}
    for cid, c in conds.items():
        cells.setdefault((c.foot_radius_m, c.extension_gain), {})[c.ad_gain] = cid

    def both(a, b):
        if len(a) > 1 and len(b) > 1:
            sps.ttest_ind(a, b, equal_var=True)
            sps.ttest_ind(a, b, equal_var=False)

    empty = []
    for by_ad in cells.values():
        ce = energy.get(by_ad[None], empty)
        ads = [energy.get(cid, empty) for ad, cid in by_ad.items() if ad is not None]
        sps.f_oneway(*ads)
        both(np.concatenate(ads), ce)
        for ad, cid in by_ad.items():
            if ad is not None:
                both(energy.get(cid, empty), ce)
                both(apex.get(cid, empty), apex.get(by_ad[None], empty))
    frame = exps.assign(foot=[conds[c].foot_radius_m for c in exps["condition_id"]],
                        k=[conds[c].extension_stiffness_n_per_m for c in exps["condition_id"]],
                        controller=[conds[c].controller for c in exps["condition_id"]],
                        day_key=exps["date"].astype(str))
    formula = "joules_per_jump ~ C(foot) * C(k) * C(controller)"
    anova_lm(smf.ols(formula, data=frame).fit(), typ=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        smf.mixedlm(formula, data=frame, groups=frame["day_key"]).fit()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warehouse", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    t0 = time.perf_counter()
    from hopstudy.analysis import _stored_protocol, analyze
    from hopstudy.store import Warehouse
    from hopstudy.store.stats_sql import analysis_is_stale

    t_import = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="bench-analyze-") as tmpdir:
        tmp = Path(tmpdir)
        path = whole_study_copy(tmp, args.warehouse)
        with Warehouse.open(path) as wh:
            n_exp = wh.con.execute("SELECT count(*) FROM experiments WHERE status = 'ok'").fetchone()[0]
            n_jumps = wh.con.execute("SELECT count(*) FROM jumps WHERE decision = 'accepted'").fetchone()[0]
            print(f"study: {n_exp} usable experiments, {n_jumps} accepted jumps")
            t0 = time.perf_counter()
            first = analyze(wh)
            t_cold = time.perf_counter() - t0
            warm, base, stale = [], [], []
            protocol = _stored_protocol(wh)
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                analyze(wh)
                warm.append(time.perf_counter() - t0)
                base.append(_baseline(wh, protocol))
                t0 = time.perf_counter()
                analysis_is_stale(wh)
                stale.append(time.perf_counter() - t0)
    an, b, st = statistics.median(warm), statistics.median(base), statistics.median(stale)
    print(f"rows: {sum(first.table_rows.values())} in {len(first.table_rows)} tables")
    print(f"import hopstudy.analysis   {t_import:7.2f} s")
    print(f"analyze, first in process  {t_cold:7.2f} s (includes statsmodels' first import and fits)")
    print(f"analyze, warm              {an:7.2f} s (median of {args.repeat})  target < 3 s: "
          f"{'ok' if an < 3 else 'MISSED'}")
    print(f"analysis_is_stale          {st:7.3f} s (input hash over every input row)")
    print(f"baseline (bare scipy/statsmodels, same comparisons) {b:7.3f} s; analyze / baseline = {an / b:.1f}x")


if __name__ == "__main__":
    main()
