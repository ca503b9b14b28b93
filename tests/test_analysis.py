"""The analysis stage on a warehouse whose `experiments` and `jumps` hold generated rows in exactly the
contract columns: every table filled on the paper's full design, p-values equal to scipy's on the same
rows (computed here by a second route), degenerate cells give note rows, staleness, exploratory labels."""

from __future__ import annotations

import math
from datetime import date, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps
from statsmodels.stats.weightstats import ttest_ind, ttost_ind

from hopstudy.analysis import TABLES, analyze
from hopstudy.store.db import Warehouse
from hopstudy.store.plan_sql import save_protocol
from hopstudy.store.stats_sql import analysis_is_stale, read_result
from tests.conftest import run_cli

SAVINGS = {(0, 1): 0.15, (0, 0): 0.14, (1, 1): 0.11, (1, 0): 0.10}  # (foot index small=0, stiff=1)


def _replace_with_table(wh: Warehouse, name: str, ddl: str) -> None:
    kind = wh.con.execute("SELECT table_type FROM information_schema.tables WHERE table_name = ?", [name]).fetchone()
    if kind is not None:
        wh.con.execute(f"DROP {'VIEW' if kind[0] == 'VIEW' else 'TABLE'} {name}")
    wh.con.execute(ddl)


def build_study(path: Path, protocol, per_condition: int = 10, seed: int = 1, jumps_per: int = 25,
                sizes: dict[str, int] | None = None, noise: float = 1.0,
                savings: dict[tuple[int, int], float] = SAVINGS) -> tuple[Warehouse, pd.DataFrame, pd.DataFrame]:
    """A warehouse with the protocol stored and generated experiments and jumps of every condition.
    `sizes` overrides the number of usable experiments of a condition (by code); `noise` scales the
    spread; `savings` maps (foot index from small, stiffness index from soft) to the true savings."""
    wh = Warehouse.open(path)
    save_protocol(wh, protocol)
    _replace_with_table(wh, "experiments", """CREATE TABLE experiments (
        experiment_id TEXT, condition_id TEXT, date DATE, starts INTEGER, jumps INTEGER, duration_min DOUBLE,
        charged_mah DOUBLE, passive_mah DOUBLE, corrected_mah DOUBLE, joules_per_jump DOUBLE, status TEXT,
        source_sha256 TEXT, plan_id TEXT, day INTEGER)""")
    _replace_with_table(wh, "jumps", """CREATE TABLE jumps (
        jump_id TEXT, experiment_id TEXT, jump_index INTEGER, t_release_s DOUBLE, t_touchdown_s DOUBLE,
        t_liftoff_s DOUBLE, t_apex_s DOUBLE, apex_m DOUBLE, flight_s DOUBLE, auto_flags VARCHAR[],
        decision TEXT, decided_by TEXT, decided_at TIMESTAMPTZ)""")
    rng = np.random.default_rng(seed)
    conds = protocol.conditions()
    feet = sorted({c.foot_radius_m for c in conds})
    stiffs = sorted({c.extension_stiffness_n_per_m for c in conds})
    day_effect = rng.normal(0, 0.15 * noise, 40)
    exps, jumps = [], []
    n = 0
    for c in conds:
        fi, si = feet.index(c.foot_radius_m), stiffs.index(c.extension_stiffness_n_per_m)
        ce_mean = 22.0 + 2.0 * si + 0.1 * fi
        mean = ce_mean * (1 - savings[(fi, si)]) if c.controller == "AD" else ce_mean
        count = (sizes or {}).get(c.code, per_condition + (2 if c.controller == "CE" else 0))
        for k in range(count + 1):
            n += 1
            day = int(rng.integers(0, 40))
            joules = mean + day_effect[day] + noise * rng.normal(0, 0.5 if c.controller == "CE" else 0.25)
            status = "ok" if k < count else "missing_charge"
            eid = f"E{n:04d}"
            exps.append({
                "experiment_id": eid, "condition_id": c.condition_id, "date": date(2021, 3, 1) + timedelta(days=day),
                "starts": int(rng.choice([1, 1, 1, 1, 2, 3])), "jumps": 25, "duration_min": 12.0,
                "charged_mah": 200.0, "passive_mah": 86.2, "corrected_mah": 113.8,
                "joules_per_jump": joules if status == "ok" else None, "status": status,
                "source_sha256": f"{n:064x}", "plan_id": "P1", "day": day + 1})
            apex = 0.30 + (0.001 if c.controller == "AD" else 0.0)
            for j in range(1, jumps_per + 1):
                u = rng.random()
                jumps.append({
                    "jump_id": f"{eid}/{j}", "experiment_id": eid, "jump_index": j,
                    "apex_m": apex + rng.normal(0, 0.008), "flight_s": 0.2, "auto_flags": [],
                    "decision": "accepted" if u < 0.9 else ("rejected" if u < 0.97 else "pending")})
    ex, jp = pd.DataFrame(exps), pd.DataFrame(jumps)
    wh.con.register("ex", ex)
    wh.con.execute("INSERT INTO experiments BY NAME SELECT * FROM ex")
    wh.con.register("jp", jp)
    wh.con.execute("INSERT INTO jumps BY NAME SELECT * FROM jp")
    wh.con.unregister("ex")
    wh.con.unregister("jp")
    conditions = pd.DataFrame([c.__dict__ for c in conds])
    return wh, ex.merge(conditions, on="condition_id"), jp.merge(ex[["experiment_id", "condition_id", "status"]])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    from hopstudy.protocol import load_protocol
    from tests.conftest import PROTOCOL_PATH

    protocol = load_protocol(PROTOCOL_PATH)
    path = tmp_path_factory.mktemp("analysis") / "study.duckdb"
    wh, ex, jp = build_study(path, protocol)
    report = analyze(wh, protocol)
    yield {"wh": wh, "ex": ex, "jp": jp, "report": report, "protocol": protocol, "path": path}
    wh.close()


def _energy(ex: pd.DataFrame, **eq) -> np.ndarray:
    sel = ex[ex["status"] == "ok"]
    for k, v in eq.items():
        sel = sel[sel[k] == v] if v is not None else sel[sel[k].isna()]
    return sel["joules_per_jump"].to_numpy(float)


def _paper_t(a: np.ndarray, b: np.ndarray, alpha: float = 0.05) -> tuple[str, float, float]:
    """Second route: scipy's F distribution for the variance pre-test, then scipy's ttest_ind."""
    f = np.var(a, ddof=1) / np.var(b, ddof=1)
    p_f = 2 * min(sps.f.cdf(f, a.size - 1, b.size - 1), sps.f.sf(f, a.size - 1, b.size - 1))
    equal = p_f >= alpha
    return ("student" if equal else "welch", sps.ttest_ind(a, b, equal_var=equal).pvalue,
            sps.ttest_ind(a, b, equal_var=False).pvalue)


def test_every_table_filled_on_the_full_design(study):
    wh, report = study["wh"], study["report"]
    expected = {"table1_anova": 4, "table2_pooled": 4, "table3_pairwise": 20, "table4_savings": 4,
                "savings_by_ad": 20, "table5_foot_size": 14, "pooled_by_stiffness": 2, "heights_vs_ce": 20,
                "several_starts": 26, "accepted_jump_counts": 24, "power_analysis": 24}
    for name in TABLES:
        frame = read_result(wh, name)
        assert len(frame) == report.table_rows[name] > 0, name
        assert (frame["analysis_run_id"] == report.analysis_run_id).all()
        if name in expected:
            assert len(frame) == expected[name], name
    for name in ("table1_anova", "table2_pooled", "table3_pairwise", "table4_savings", "table5_foot_size",
                 "pooled_by_stiffness", "heights_vs_ce"):
        frame = read_result(wh, name)
        assert frame["p_value"].notna().all(), name
        assert frame["input_ids"].map(len).gt(0).all(), name
    t4 = read_result(wh, "table4_savings")
    assert t4[["ci_low_pct", "ci_high_pct", "delta_low_pct", "bootstrap_high_pct"]].notna().all().all()
    assert ((t4["ci_low_pct"] < t4["savings_pct"]) & (t4["savings_pct"] < t4["ci_high_pct"])).all()
    assert (t4["bootstrap_seed"] == study["protocol"].analysis.bootstrap_seed).all()
    t5 = read_result(wh, "table5_foot_size")
    assert sorted(t5.groupby(["controller", "pooled"]).size().tolist()) == [2, 2, 10]
    assert (t5.loc[t5["pooled"] | (t5["controller"] == "CE"), "ad_coefficient_kg_per_s"].isna()).all()
    assert set(wh.query_df("SELECT DISTINCT term FROM whole_design_anova")["term"]) >= {
        "foot_radius_m", "extension_stiffness_n_per_m", "controller", "Residual"}
    mm = read_result(wh, "mixed_model")
    assert mm["estimate"].notna().all() and mm["n_days"].iloc[0] > 1 and mm["boundary"].notna().all()
    pw = read_result(wh, "power_analysis")
    assert sorted(pw["savings_pct"].unique().tolist()) == [5.0, 10.0, 15.0]
    assert pw["n_per_condition_needed"].notna().all()
    assert (pw["achieved_power"].between(0, 1) | pw["note"].notna()).all()
    big = pw[pw["comparison"] == "per_ad_coefficient"].sort_values("savings_pct")
    assert (big.groupby(["foot_radius_m", "extension_stiffness_n_per_m"])["n_per_condition_needed"]
            .apply(lambda s: s.is_monotonic_decreasing).all())
    run = wh.query_df("SELECT * FROM analysis_runs")
    assert len(run) == 1 and run["input_hash"].iloc[0] == report.input_hash
    nan_cells = wh.con.execute(
        "SELECT count(*) FROM table3_pairwise WHERE isnan(p_value) OR isnan(t_statistic)").fetchone()[0]
    assert nan_cells == 0


def test_pvalues_equal_scipy_on_the_same_rows(study):
    wh, ex, jp = study["wh"], study["ex"], study["jp"]
    t1 = read_result(wh, "table1_anova")
    for r in t1.itertuples():
        groups = [_energy(ex, foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, ad_gain=g)
                  for g in sorted(study["protocol"].factors.ad_gains)]
        assert r.p_value == pytest.approx(sps.f_oneway(*groups).pvalue, rel=1e-9)
        assert r.f_statistic == pytest.approx(sps.f_oneway(*groups).statistic, rel=1e-9)
    t2 = read_result(wh, "table2_pooled")
    for r in t2.itertuples():
        ad = _energy(ex, foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, controller="AD")
        ce = _energy(ex, foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, controller="CE")
        test, p, p_welch = _paper_t(ad, ce)
        assert (r.test, r.n_ad, r.n_ce) == (test, ad.size, ce.size)
        assert r.p_value == pytest.approx(p, rel=1e-9) and r.welch_p_value == pytest.approx(p_welch, rel=1e-9)
    t3 = read_result(wh, "table3_pairwise")
    expected_p = []
    for r in t3.itertuples():
        ad = _energy(ex, foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, ad_gain=r.ad_gain)
        ce = _energy(ex, foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, controller="CE")
        test, p, p_welch = _paper_t(ad, ce)
        assert r.test == test and r.p_value == pytest.approx(p, rel=1e-9)
        assert r.welch_p_value == pytest.approx(p_welch, rel=1e-9)
        mine = ex[(ex["status"] == "ok") & (ex["foot_radius_m"] == r.foot_radius_m)
                  & (ex["extension_gain"] == r.extension_gain)
                  & ((ex["ad_gain"] == r.ad_gain) | (ex["controller"] == "CE"))]
        assert sorted(r.input_ids) == sorted(mine["experiment_id"])
        expected_p.append(p)
    m = len(expected_p)
    order = np.argsort(expected_p)
    holm = np.minimum(np.maximum.accumulate((m - np.arange(m)) * np.sort(expected_p)), 1.0)
    assert t3["p_holm"].to_numpy()[order] == pytest.approx(holm, rel=1e-9)
    t4 = read_result(wh, "table4_savings")
    for r in t4.itertuples():
        ad = _energy(ex, foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, controller="AD")
        ce = _energy(ex, foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, controller="CE")
        assert r.savings_pct == pytest.approx(100 * (ce.mean() - ad.mean()) / ce.mean(), rel=1e-12)
    branches = set(t2["test"]) | set(t3["test"])
    assert branches == {"student", "welch"}  # the F-test picks both branches on these data
    t5 = read_result(wh, "table5_foot_size")
    feet = sorted(study["protocol"].factors.foot_radius_m)
    for r in t5.itertuples():
        sel = {"extension_gain": r.extension_gain, "controller": r.controller}
        if not r.pooled and r.controller == "AD":
            sel["ad_gain"] = r.ad_gain
        large, small = _energy(ex, foot_radius_m=feet[-1], **sel), _energy(ex, foot_radius_m=feet[0], **sel)
        test, p, _ = _paper_t(large, small)
        assert (r.test, r.n_large, r.n_small) == (test, large.size, small.size)
        assert r.p_value == pytest.approx(p, rel=1e-9)
    heights = read_result(wh, "heights_vs_ce")
    ok = jp[(jp["decision"] == "accepted") & (jp["status"] == "ok")]
    cid = {(c.foot_radius_m, c.extension_gain, c.ad_gain): c.condition_id for c in study["protocol"].conditions()}
    for r in heights.itertuples():
        ad = ok.loc[ok["condition_id"] == cid[(r.foot_radius_m, r.extension_gain, r.ad_gain)], "apex_m"].to_numpy()
        ce = ok.loc[ok["condition_id"] == cid[(r.foot_radius_m, r.extension_gain, None)], "apex_m"].to_numpy()
        test, p, _ = _paper_t(ad, ce)
        assert (r.test, r.n_ad, r.n_ce) == (test, ad.size, ce.size)
        assert r.p_value == pytest.approx(p, rel=1e-9)
        assert r.diff_mm == pytest.approx(1000 * (ad.mean() - ce.mean()), rel=1e-9)
        assert len(r.input_ids) == ad.size + ce.size and all("/" in i for i in r.input_ids)
        # AD 1 mm higher, SE of the difference under 1 mm: non-inferior at the protocol's 10 mm margin.
        usevar = "pooled" if test == "student" else "unequal"
        margin_m = study["protocol"].analysis.height_margin_mm / 1000
        assert r.margin_mm == 10.0 and r.noninferior is True
        assert r.noninferiority_p_value == pytest.approx(
            ttest_ind(ad, ce, alternative="larger", usevar=usevar, value=-margin_m)[1], rel=1e-9)
        assert r.equivalence_p_value == pytest.approx(ttost_ind(ad, ce, -margin_m, margin_m, usevar=usevar)[0],
                                                      rel=1e-9)
    pooled = read_result(wh, "pooled_by_stiffness")
    for r in pooled.itertuples():
        ad = _energy(ex, extension_gain=r.extension_gain, controller="AD")
        ce = _energy(ex, extension_gain=r.extension_gain, controller="CE")
        assert r.p_value == pytest.approx(_paper_t(ad, ce)[1], rel=1e-9)


def test_counts_and_exclusions(study):
    wh, ex, jp, report = study["wh"], study["ex"], study["jp"], study["report"]
    assert report.n_experiments_used == int((ex["status"] == "ok").sum())
    assert report.n_experiments_excluded == int((ex["status"] != "ok").sum()) > 0
    assert report.n_jumps_used == int(((jp["decision"] == "accepted") & (jp["status"] == "ok")).sum())
    counts = read_result(wh, "accepted_jump_counts").set_index("condition_id")
    truth = jp.groupby("condition_id")["decision"].value_counts().unstack(fill_value=0)
    for cid, r in counts.iterrows():
        expected = tuple(truth.loc[cid, ["accepted", "rejected", "pending"]])
        assert (r["accepted"], r["rejected"], r["pending"]) == expected
        assert r["detected"] == truth.loc[cid].sum()
    starts = read_result(wh, "several_starts")
    assert set(starts["scope"]) == {"condition", "overall", "overall_within_condition"}
    within = starts[starts["scope"] == "overall_within_condition"].iloc[0]
    assert within["n_several"] + within["n_one"] == report.n_experiments_used


def test_predictions_checked_against_measured_tables(study):
    wh = study["wh"]
    checks = wh.query_df("SELECT * FROM predictions_vs_results WHERE kind = 'check'").set_index("prediction")
    t4 = read_result(wh, "table4_savings").set_index(["foot_radius_m", "extension_stiffness_n_per_m"])["savings_pct"]
    feet, stiffs = sorted(t4.index.levels[0]), sorted(t4.index.levels[1])
    expected = t4.idxmax() == (feet[0], stiffs[-1]) and t4.idxmin() == (feet[-1], stiffs[0])
    assert checks.loc["savings_ordering", "holds"] == expected
    assert "%" in checks.loc["savings_ordering", "evidence"]
    assert checks.loc["ce_independent_of_foot_size", "verdict"] in ("holds", "does not hold")
    t5 = read_result(wh, "table5_foot_size")
    ce_p = t5.loc[t5["controller"] == "CE", "p_value"]
    assert checks.loc["ce_independent_of_foot_size", "holds"] == bool((ce_p >= 0.05).all())
    assert checks.loc["simulated_savings_ordering", "verdict"] == "untestable"
    assert "hopstudy predict" in checks.loc["simulated_savings_ordering", "note"]


@pytest.mark.parametrize("savings, verdict", [
    (SAVINGS, "holds"), ({(0, 1): 0.10, (0, 0): 0.14, (1, 1): 0.11, (1, 0): 0.15}, "does not hold")])
def test_savings_ordering_verdict(tmp_path, protocol, savings, verdict):
    wh, _, _ = build_study(tmp_path / "o.duckdb", protocol, per_condition=4, jumps_per=1, noise=0.05,
                           savings=savings)
    analyze(wh, protocol)
    row = wh.query_df("SELECT * FROM predictions_vs_results WHERE prediction = 'savings_ordering'").iloc[0]
    assert row["verdict"] == verdict and row["holds"] == (verdict == "holds")
    stiff = max(c.extension_stiffness_n_per_m for c in protocol.conditions())
    small_stiff = f"{min(protocol.factors.foot_radius_m):g} m / {stiff:g} N/m: {100 * savings[(0, 1)]:.1f} %"
    assert small_stiff in row["evidence"]
    wh.close()


def test_degenerate_condition_gives_a_note_row_not_nan(tmp_path, protocol):
    lonely = protocol.conditions()[1]  # an AD condition
    assert lonely.controller == "AD"
    wh, ex, _ = build_study(tmp_path / "d.duckdb", protocol, sizes={lonely.code: 1})
    analyze(wh, protocol)
    t3 = read_result(wh, "table3_pairwise")
    row = t3[t3["ad_gain"] == lonely.ad_gain]
    row = row[(row["foot_radius_m"] == lonely.foot_radius_m) & (row["extension_gain"] == lonely.extension_gain)].iloc[0]
    assert row["n_ad"] == 1 and pd.isna(row["p_value"]) and pd.isna(row["test"])
    assert "need at least 2" in row["note"]
    assert pd.isna(row["p_holm"]) and t3["p_holm"].notna().sum() == 19
    by_ad = read_result(wh, "savings_by_ad")
    assert by_ad["note"].notna().sum() == 1 and by_ad["ci_low_pct"].isna().sum() == 1
    t1 = read_result(wh, "table1_anova")
    one = t1[(t1["foot_radius_m"] == lonely.foot_radius_m) & (t1["extension_gain"] == lonely.extension_gain)].iloc[0]
    assert one["p_value"] == pytest.approx(sps.f_oneway(*[
        _energy(ex, foot_radius_m=lonely.foot_radius_m, extension_gain=lonely.extension_gain, ad_gain=g)
        for g in sorted(protocol.factors.ad_gains)]).pvalue, rel=1e-9)
    assert "single value" in one["note"]
    for name in TABLES:
        cols = [r[0] for r in wh.con.execute(
            "SELECT column_name FROM information_schema.columns WHERE table_name = ? AND data_type = 'DOUBLE'",
            [name]).fetchall()]
        if cols:
            where = " OR ".join(f"isnan({c})" for c in cols)
            assert wh.con.execute(f"SELECT count(*) FROM {name} WHERE {where}").fetchone()[0] == 0, name
    wh.close()


def test_empty_condition_is_explained(tmp_path, protocol):
    ce = protocol.conditions()[0]
    wh, _, _ = build_study(tmp_path / "e.duckdb", protocol, sizes={ce.code: 0})
    analyze(wh, protocol)
    t2 = read_result(wh, "table2_pooled")
    row = t2[(t2["foot_radius_m"] == ce.foot_radius_m) & (t2["extension_gain"] == ce.extension_gain)].iloc[0]
    assert row["n_ce"] == 0 and pd.isna(row["p_value"]) and row["note"]
    t4 = read_result(wh, "table4_savings")
    assert t4["note"].notna().sum() == 1 and t4["savings_pct"].isna().sum() == 1
    wh.close()


def test_staleness_follows_the_inputs(tmp_path, protocol):
    wh, _, _ = build_study(tmp_path / "s.duckdb", protocol, per_condition=3, jumps_per=3)
    assert analysis_is_stale(wh)
    first = analyze(wh, protocol)
    assert not analysis_is_stale(wh)
    wh.con.execute("UPDATE jumps SET decision = 'rejected' WHERE jump_id = 'E0001/1'")
    assert analysis_is_stale(wh)
    second = analyze(wh, protocol)
    assert second.input_hash != first.input_hash and not analysis_is_stale(wh)
    wh.con.execute("UPDATE experiments SET joules_per_jump = joules_per_jump + 1e-9 WHERE experiment_id = 'E0002'")
    assert analysis_is_stale(wh)
    third = analyze(wh, protocol)
    runs = wh.query_df("SELECT analysis_run_id FROM analysis_runs")
    assert len(runs) == 3
    stored = wh.query_df("SELECT DISTINCT analysis_run_id FROM table3_pairwise")
    assert stored["analysis_run_id"].tolist() == [third.analysis_run_id]
    wh.close()


def test_plan_is_honoured_and_unplanned_is_exploratory(tmp_path, protocol):
    wh, ex, _ = build_study(tmp_path / "x.duckdb", protocol, per_condition=4, jumps_per=2)
    report = analyze(wh, protocol)
    assert set(report.exploratory_tables) == {"whole_design_anova", "mixed_model", "power_analysis"}
    for name in TABLES:
        flags = read_result(wh, name)["exploratory"]
        assert flags.all() if name in report.exploratory_tables else not flags.any(), name

    revised = protocol.model_copy(update={"analysis": protocol.analysis.model_copy(update={
        "planned": ["table1_anova", "table3_pairwise", "power"], "two_sample_procedure": "welch",
        "pool_ad_coefficients": False, "alpha": 0.01})})
    assert revised.protocol_id != protocol.protocol_id
    report = analyze(wh, revised)
    assert report.data_protocol_id == protocol.protocol_id and report.n_experiments_used > 0
    for name in TABLES:
        flags = read_result(wh, name)["exploratory"]
        if name in ("table1_anova", "table3_pairwise", "power_analysis"):
            assert not flags.any(), name
        else:
            assert flags.all(), name
    t3 = read_result(wh, "table3_pairwise")
    assert (t3["test"] == "welch").all() and (t3["p_value"] == t3["welch_p_value"]).all()
    assert (t3["significant"] == (t3["p_value"] < 0.01)).all()
    r = t3.iloc[0]
    ad = _energy(ex, foot_radius_m=r["foot_radius_m"], extension_gain=r["extension_gain"], ad_gain=r["ad_gain"])
    ce = _energy(ex, foot_radius_m=r["foot_radius_m"], extension_gain=r["extension_gain"], controller="CE")
    welch = sps.ttest_ind(ad, ce, equal_var=False)
    ci = welch.confidence_interval(0.99)
    assert (r["mean_diff_ci_low"], r["mean_diff_ci_high"]) == pytest.approx((ci.low, ci.high), rel=1e-9)
    assert wh.query_df("SELECT alpha FROM analysis_runs ORDER BY created_at DESC LIMIT 1")["alpha"][0] == 0.01
    wh.close()


def test_predictions_beside_measured_means(tmp_path, protocol):
    wh, _, _ = build_study(tmp_path / "p.duckdb", protocol, per_condition=4, jumps_per=2)
    feet = sorted(protocol.factors.foot_radius_m)
    stiffs = sorted({c.extension_stiffness_n_per_m for c in protocol.conditions()})
    rows = []
    for i, c in enumerate(protocol.conditions()):
        fi, si = feet.index(c.foot_radius_m), stiffs.index(c.extension_stiffness_n_per_m)
        ce = 10.0 + si
        joules = ce * (1 - SAVINGS[(fi, si)]) if c.controller == "AD" else ce
        rows.append((c.condition_id, i, c.controller, c.foot_radius_m, c.extension_stiffness_n_per_m,
                     c.ad_coefficient_kg_per_s, joules, 12.0 + joules))
    for cid, i, controller, foot, k, d, joules, cal in rows:
        wh.con.execute(
            "INSERT INTO predictions (run_id, point_index, sweep_name, condition_id, mode, controller, foot_radius_m,"
            " extension_stiffness_n_per_m, ad_coefficient_kg_per_s, kg_scale, bg_scale, v0_m_per_s, dt_s, joules,"
            " status, calibration_offset_j, calibrated_joules, simulator_version)"
            " VALUES ('run1', ?, 'paper', ?, 'paper', ?, ?, ?, ?, 1, 1, -1, 1e-6, ?, 'ok', 12.0, ?, 'test')",
            [i, cid, controller, foot, k, d, joules, cal])
    analyze(wh, protocol)
    pv = read_result(wh, "predictions_vs_results")
    cond = pv[pv["kind"] == "condition"]
    assert len(cond) == 24 and cond["predicted_j"].notna().all() and cond["calibrated_j"].notna().all()
    assert (cond["prediction_run_id"] == "run1").all()
    assert cond["diff_calibrated_j"].to_numpy() == pytest.approx(
        (cond["calibrated_j"] - cond["measured_mean_j"]).to_numpy())
    check = pv[(pv["kind"] == "check") & (pv["prediction"] == "simulated_savings_ordering")].iloc[0]
    assert check["verdict"] in ("holds", "does not hold") and "calibrated" in check["evidence"]
    wh.close()


def test_cli_analyze_prints_a_summary(study, tmp_path):
    study["wh"].close()
    try:
        res = run_cli("analyze", "--warehouse", str(study["path"]))
        assert res.returncode == 0, res.stderr
        assert "table4_savings" in res.stdout and "run" in res.stdout
        sql = run_cli("sql", "select foot_radius_m, savings_pct, ci_low_pct from table4_savings", "--format", "csv",
                      "--warehouse", str(study["path"]))
        assert sql.returncode == 0, sql.stderr
        assert len(sql.stdout.strip().splitlines()) == 5
        bad = run_cli("analyze", "--warehouse", str(tmp_path / "none" / "x.duckdb"))
        assert bad.returncode == 1 and bad.stderr.startswith("error:") and len(bad.stderr.strip().splitlines()) == 1
    finally:
        study["wh"] = Warehouse.open(study["path"])


def test_ids_name_real_inputs(study):
    wh, ex = study["wh"], study["ex"]
    ok_ids = set(ex.loc[ex["status"] == "ok", "experiment_id"])
    for name in ("table1_anova", "table2_pooled", "table3_pairwise", "table4_savings", "table5_foot_size",
                 "pooled_by_stiffness", "several_starts", "whole_design_anova", "mixed_model"):
        ids = {i for row in read_result(wh, name)["input_ids"] for i in row}
        assert ids and ids <= ok_ids, name
    assert not math.isnan(study["report"].elapsed_s)


def test_a_sweep_of_grid_points_leaves_the_analysis_fresh(tmp_path, protocol):
    """A sweep's points belong to no condition and the analysis never reads them: `hopstudy sweep` after
    `analyze` must not make the analysis (status, report) say its inputs changed; a prediction of a
    condition still does."""
    path = tmp_path / "s.duckdb"
    wh, _, _ = build_study(path, protocol, per_condition=3, jumps_per=3)
    analyze(wh, protocol)
    wh.close()
    grid = tmp_path / "grid.csv"
    grid.write_text("foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835.36,\n")
    res = run_cli("sweep", str(grid), "--out", str(tmp_path / "out.csv"), "--warehouse", str(path))
    assert res.returncode == 0, res.stderr
    with Warehouse.open(path) as wh:
        assert wh.con.execute("SELECT count(*) FROM predictions WHERE condition_id IS NULL").fetchone()[0] == 1
        assert not analysis_is_stale(wh)
        cid = protocol.conditions()[0].condition_id
        wh.con.execute(
            "INSERT INTO predictions (run_id, point_index, sweep_name, condition_id, mode, controller, foot_radius_m,"
            " extension_stiffness_n_per_m, kg_scale, bg_scale, v0_m_per_s, dt_s, joules, status, simulator_version)"
            " VALUES ('run1', 0, 'paper', ?, 'paper', 'CE', 0.051, 1091.36, 1, 1, -1, 1e-6, 30.0, 'ok', 'test')", [cid])
        assert analysis_is_stale(wh)


def test_a_group_without_spread_gets_a_power_caveat(tmp_path, protocol):
    """CE experiments of one cell all at the same joules per jump (the same whole-mAh charge): its SD of 0
    makes the achieved power look certain; the row says why it is overstated."""
    wh, _, _ = build_study(tmp_path / "z.duckdb", protocol)
    ce = next(c for c in protocol.conditions() if c.controller == "CE")
    wh.con.execute("UPDATE experiments SET joules_per_jump = 22.0 WHERE condition_id = ? AND status = 'ok'",
                   [ce.condition_id])
    analyze(wh, protocol)
    power = read_result(wh, "power_analysis")
    wh.close()
    cell = (power["foot_radius_m"] == ce.foot_radius_m) & (power["extension_gain"] == ce.extension_gain)
    assert (power.loc[cell, "sd_ce"] == 0).all()
    n_ce = int(power.loc[cell, "n_ce"].iloc[0])
    caveat = (f"the {n_ce} CE experiments all gave the same joules per jump (SD 0): the power is computed as if"
              " that group did not vary, so it is overstated and the experiments needed understated")
    assert power.loc[cell, "note"].fillna("").str.contains(caveat, regex=False).all()
    assert not power.loc[~cell, "note"].fillna("").str.contains("SD 0", regex=False).any()
