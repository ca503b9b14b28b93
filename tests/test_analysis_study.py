"""End to end: a generated study of the paper's full design in the real raw formats (24 conditions,
>= 10 experiments each), ingested, segmented and reviewed by the real stages, then analysed. The
tables' p-values are checked against scipy on the rows read here from the contract views."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps
from statsmodels.stats.weightstats import ttest_ind, ttost_ind

from hopstudy.analysis import TABLES, analyze
from hopstudy.ingest_stage import ingest_paths
from hopstudy.jumps import segment_all
from hopstudy.plan import make_plan, store_plan
from hopstudy.review import decisions
from hopstudy.store.db import Warehouse
from hopstudy.store.stats_sql import analysis_is_stale, read_result
from hopstudy.synth.study import write_study


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    from hopstudy.protocol import load_protocol
    from tests.conftest import PROTOCOL_PATH

    protocol = load_protocol(PROTOCOL_PATH)
    root = tmp_path_factory.mktemp("study")
    plan = make_plan(protocol, 25, 12, "auto", 11)
    truth = write_study(root / "raw", plan, protocol, seed=11, pot_duration_s=17.5, pot_jumps=2, pot_every=5,
                        damage_every=0, charger_share=0.1)
    wh = Warehouse.open(root / "study.duckdb")
    store_plan(wh, protocol, plan)
    ingest_paths(wh, [root / "raw"], protocol=protocol)
    segment_all(wh, protocol)
    decisions.accept_unflagged(wh, "test")
    pending = wh.query_df("SELECT jump_id FROM jumps WHERE decision = 'pending' ORDER BY jump_id")["jump_id"]
    for i, jump_id in enumerate(pending):  # short logs are flagged for their jump count; keep most of them
        if i % 10:
            decisions.accept(wh, jump_id, "test", "short synthetic log: jump count flag expected")
        else:
            decisions.reject(wh, jump_id, "test", "kept out to test rejections")
    report = analyze(wh, protocol)
    yield {"wh": wh, "protocol": protocol, "truth": truth, "report": report}
    wh.close()


def _paper_p(a: np.ndarray, b: np.ndarray, alpha: float = 0.05) -> tuple[str, float]:
    f = np.var(a, ddof=1) / np.var(b, ddof=1)
    p_f = 2 * min(sps.f.cdf(f, a.size - 1, b.size - 1), sps.f.sf(f, a.size - 1, b.size - 1))
    equal = p_f >= alpha
    return ("student" if equal else "welch"), sps.ttest_ind(a, b, equal_var=equal).pvalue


def test_generated_study_fills_every_table(study):
    wh, report = study["wh"], study["report"]
    per_condition = wh.query_df("SELECT condition_id, count(*) AS n FROM experiments WHERE status = 'ok' GROUP BY 1")
    assert len(per_condition) == 24 and per_condition["n"].min() >= 10
    assert report.n_experiments_used == per_condition["n"].sum() and report.n_jumps_used > 0
    for name in TABLES:
        assert report.table_rows[name] > 0, name
        assert len(read_result(wh, name)) == report.table_rows[name], name
    for name in ("table1_anova", "table2_pooled", "table3_pairwise", "table4_savings", "savings_by_ad",
                 "table5_foot_size", "pooled_by_stiffness"):
        frame = read_result(wh, name)
        assert frame["p_value"].notna().all() and frame["note"].isna().all(), name
    heights = read_result(wh, "heights_vs_ce")
    testable = (heights["n_ad"] >= 2) & (heights["n_ce"] >= 2)
    assert testable.sum() >= 5
    assert heights.loc[testable, "p_value"].notna().all()
    assert heights.loc[~testable, "p_value"].isna().all() and heights.loc[~testable, "note"].notna().all()
    t4 = read_result(wh, "table4_savings")
    assert t4["savings_pct"].between(5, 20).all()
    assert (t4["ci_low_pct"] < t4["savings_pct"]).all() and (t4["savings_pct"] < t4["ci_high_pct"]).all()
    assert not analysis_is_stale(wh)


def test_generated_study_pvalues_equal_scipy(study):
    wh, alpha = study["wh"], study["protocol"].analysis.alpha
    ex = wh.query_df("SELECT e.experiment_id, e.joules_per_jump, c.* FROM experiments e JOIN conditions c"
                     " USING (condition_id) WHERE e.status = 'ok'")

    def energy(**eq) -> np.ndarray:
        sel = ex
        for k, v in eq.items():
            sel = sel[sel[k] == v]
        return sel["joules_per_jump"].to_numpy(float)

    for r in read_result(wh, "table1_anova").itertuples():
        groups = [energy(foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, ad_gain=g)
                  for g in sorted(study["protocol"].factors.ad_gains)]
        assert r.p_value == pytest.approx(sps.f_oneway(*groups).pvalue, rel=1e-9)
    for r in read_result(wh, "table3_pairwise").itertuples():
        ad = energy(foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, ad_gain=r.ad_gain)
        ce = energy(foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, controller="CE")
        test, p = _paper_p(ad, ce, alpha)
        assert (r.test, r.n_ad, r.n_ce) == (test, ad.size, ce.size) and r.p_value == pytest.approx(p, rel=1e-9)
        assert r.welch_p_value == pytest.approx(sps.ttest_ind(ad, ce, equal_var=False).pvalue, rel=1e-9)
    for r in read_result(wh, "table2_pooled").itertuples():
        ad = energy(foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, controller="AD")
        ce = energy(foot_radius_m=r.foot_radius_m, extension_gain=r.extension_gain, controller="CE")
        assert r.p_value == pytest.approx(_paper_p(ad, ce, alpha)[1], rel=1e-9)

    jumps = wh.query_df(
        "SELECT j.apex_m, c.foot_radius_m, c.extension_gain, c.controller, c.ad_gain FROM jumps j"
        " JOIN experiments e USING (experiment_id) JOIN conditions c USING (condition_id)"
        " WHERE j.decision = 'accepted' AND e.status = 'ok'")
    for r in read_result(wh, "heights_vs_ce").itertuples():
        cell = jumps[(jumps["foot_radius_m"] == r.foot_radius_m) & (jumps["extension_gain"] == r.extension_gain)]
        ad = cell.loc[cell["ad_gain"] == r.ad_gain, "apex_m"].to_numpy(float)
        ce = cell.loc[cell["controller"] == "CE", "apex_m"].to_numpy(float)
        assert (r.n_ad, r.n_ce) == (ad.size, ce.size)
        if min(ad.size, ce.size) < 2:
            continue
        assert r.p_value == pytest.approx(_paper_p(ad, ce, alpha)[1], rel=1e-9)
        assert r.diff_mm == pytest.approx(1000 * (ad.mean() - ce.mean()), rel=1e-9)


def test_heights_noninferiority_equals_statsmodels_on_the_contract_rows(study):
    """heights_vs_ce's non-inferiority p is statsmodels' one-sided t-test of the accepted apex heights read
    back from the `jumps` view (H0: AD - CE <= -margin), with the variance the row's difference test used."""
    wh, plan = study["wh"], study["protocol"].analysis
    margin_m = plan.height_margin_mm / 1000
    jumps = wh.query_df(
        "SELECT j.apex_m, c.foot_radius_m, c.extension_gain, c.controller, c.ad_gain FROM jumps j"
        " JOIN experiments e USING (experiment_id) JOIN conditions c USING (condition_id)"
        " WHERE j.decision = 'accepted' AND e.status = 'ok'")
    heights = read_result(wh, "heights_vs_ce")
    tested = 0
    for r in heights.itertuples():
        cell = jumps[(jumps["foot_radius_m"] == r.foot_radius_m) & (jumps["extension_gain"] == r.extension_gain)]
        ad = cell.loc[cell["ad_gain"] == r.ad_gain, "apex_m"].to_numpy(float)
        ce = cell.loc[cell["controller"] == "CE", "apex_m"].to_numpy(float)
        assert r.margin_mm == plan.height_margin_mm
        if min(ad.size, ce.size) < 2:
            assert np.isnan(r.noninferiority_p_value) and pd.isna(r.noninferior) and "no t-test possible" in r.note
            continue
        tested += 1
        usevar = {"student": "pooled", "welch": "unequal"}[r.test]
        p = ttest_ind(ad, ce, alternative="larger", usevar=usevar, value=-margin_m)[1]
        assert r.noninferiority_p_value == pytest.approx(p, rel=1e-9)
        assert r.equivalence_p_value == pytest.approx(ttost_ind(ad, ce, -margin_m, margin_m, usevar=usevar)[0],
                                                      rel=1e-9)
        assert r.noninferior == bool(p < plan.alpha)
    assert tested >= 5


def test_generated_study_counts_match_the_jumps_view(study):
    wh = study["wh"]
    counts = read_result(wh, "accepted_jump_counts").set_index("condition_id")
    view = wh.query_df("SELECT e.condition_id, j.decision, count(*) AS n FROM jumps j JOIN experiments e"
                       " USING (experiment_id) GROUP BY 1, 2")
    pivot = view.pivot_table(index="condition_id", columns="decision", values="n", fill_value=0)
    for cid, r in counts.iterrows():
        got = pivot.loc[cid] if cid in pivot.index else pd.Series(dtype=float)
        assert r["accepted"] == got.get("accepted", 0) and r["detected"] == got.sum()
    stale = wh.query_df("SELECT jump_id FROM jumps WHERE decision = 'accepted' LIMIT 1")["jump_id"][0]
    decisions.reject(wh, stale, "test", "second look", method="manual")
    assert analysis_is_stale(wh)
