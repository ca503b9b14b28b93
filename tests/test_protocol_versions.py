"""Experiments under two stored versions of one protocol file: a lab that corrects its protocol's title
mid-study and plans the remaining days anew under the corrected file has one study, and `analyze` pools
both versions' experiments by condition code; a version of another design is left out and named.

Built from a generated study in the real raw formats, ingested, segmented and reviewed by the real stages
into real DuckDB files; the pooled analysis is compared with one analysis of the same raw files under one
version."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pandas as pd
import pytest
from conftest import PROTOCOL_PATH, run_cli

from hopstudy.analysis import TABLES, analyze
from hopstudy.ingest_stage import ingest_paths
from hopstudy.jumps import segment_all
from hopstudy.plan import make_plan, store_plan
from hopstudy.protocol import Protocol, load_protocol
from hopstudy.review import decisions
from hopstudy.store import report_sql, stats_sql
from hopstudy.store.db import Warehouse
from hopstudy.store.stats_sql import analysis_is_stale, read_result
from hopstudy.synth.study import write_study

DAYS, PER_DAY, SEED = 4, 6, 4
TITLE = 'title = "Active damping vs compression-extension: joules per jump on 3.4 mm glass beads"'


def _protocol_file(path: Path, ad_gains: str = "[100, 150]", title: str | None = None) -> Protocol:
    """A pilot of the paper's design: both feet, gain 400, CE and the given AD gains, 3 experiments each."""
    text = PROTOCOL_PATH.read_text(encoding="utf-8")
    for old, new in (("extension_gains = [400, 300]", "extension_gains = [400]"),
                     ("ad_gains = [50, 100, 150, 200, 250]", f"ad_gains = {ad_gains}"),
                     ("min_experiments_per_condition = 10", "min_experiments_per_condition = 3"),
                     ('name = "roberts-koditschek-2021"', 'name = "pilot"')):
        assert old in text
        text = text.replace(old, new)
    if title is not None:
        assert TITLE in text
        text = text.replace(TITLE, f'title = "{title}"')
    path.write_text(text, encoding="utf-8")
    return load_protocol(path)


def _write_sheets(raw: Path, plan, protocol: Protocol, seed: int, split_day: int) -> tuple[Path, Path]:
    """The study's files, its sheet split into the days before `split_day` and the days from it on."""
    write_study(raw, plan, protocol, seed=seed, pot_duration_s=17.5, pot_jumps=2, damage_every=0, charger_share=0.0,
                workers=1)
    sheet = raw / "sheet.csv"
    rows = list(csv.DictReader(io.StringIO(sheet.read_text(encoding="utf-8"))))
    day_of = dict(zip(plan.slots["experiment_id"], plan.slots["day"]))
    parts = []
    for name, keep in (("sheet-early.csv", lambda d: d < split_day), ("sheet-late.csv", lambda d: d >= split_day)):
        buf = io.StringIO()
        w = csv.DictWriter(buf, list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(r for r in rows if keep(day_of[r["experiment_id"]]))
        (raw / name).write_text(buf.getvalue(), encoding="utf-8")
        parts.append(raw / name)
    sheet.unlink()
    return parts[0], parts[1]


def _ingest(wh: Warehouse, protocol: Protocol, *paths: Path) -> None:
    report = ingest_paths(wh, list(paths), protocol=protocol)
    assert not report.unplanned_runs, report


def _review(wh: Warehouse, protocol: Protocol) -> None:
    """Segment, and accept every jump (the short pot logs' jumps are flagged for their count)."""
    segment_all(wh, protocol)
    decisions.accept_unflagged(wh, "test")
    for jump_id in wh.query_df("SELECT jump_id FROM jumps WHERE decision = 'pending' ORDER BY jump_id")["jump_id"]:
        decisions.accept(wh, jump_id, "test", "short synthetic log: jump count flag expected")


def _per_condition(wh: Warehouse) -> dict[str, int]:
    counts = read_result(wh, "accepted_jump_counts")
    return dict(zip(counts["condition_id"].str.split(":").str[1], counts["n_experiments_ok"]))


def _by_code(frame: pd.DataFrame) -> pd.DataFrame:
    """A result table with condition ids named by their code (the version prefix dropped), run id left out."""
    frame = frame.drop(columns=["analysis_run_id"])
    for col in [c for c in frame.columns if c.endswith("condition_id")]:
        frame[col] = frame[col].astype("string").str.split(":").str[1]
    return frame


@pytest.fixture(scope="module")
def two_versions(tmp_path_factory) -> dict:
    """Day 1 planned and ingested under the pilot's protocol; its title corrected (a new version of the
    same design) and the study planned anew under it, whose days 2-4 are ingested (the large foot's
    conditions run on days 1-2, so they have experiments under both versions): and beside it, the same
    raw files ingested under the first version alone."""
    root = tmp_path_factory.mktemp("versions")
    first = _protocol_file(root / "pilot.toml")
    corrected = _protocol_file(root / "pilot-corrected.toml", title="Active damping vs CE on 3.4 mm glass beads")
    assert corrected.protocol_id != first.protocol_id
    plan = make_plan(first, DAYS, PER_DAY, "auto", SEED)
    early, late = _write_sheets(root / "raw", plan, first, seed=9, split_day=2)
    passive = root / "raw" / "passive.csv"

    db = root / "two.duckdb"
    wh = Warehouse.open(db)
    store_plan(wh, first, plan)
    _ingest(wh, first, early, passive)
    again = make_plan(corrected, DAYS, PER_DAY, "auto", SEED)
    assert again.slots["code"].tolist() == plan.slots["code"].tolist()
    store_plan(wh, corrected, again)
    _ingest(wh, corrected, late)
    _review(wh, corrected)
    per_version = wh.query_df("SELECT c.protocol_id, count(*) AS n FROM experiments e JOIN conditions c"
                              " USING (condition_id) WHERE e.status = 'ok' GROUP BY 1")
    assert sorted(per_version["protocol_id"]) == sorted([first.protocol_id, corrected.protocol_id])
    wh.close()

    one = root / "one.duckdb"
    ref = Warehouse.open(one)
    store_plan(ref, first, plan)
    _ingest(ref, first, early, passive, late)
    _review(ref, first)
    reference = analyze(ref)
    ref_tables = {name: read_result(ref, name) for name in TABLES}
    ref_counts = _per_condition(ref)
    ref.close()
    return {"root": root, "db": db, "first": first, "corrected": corrected, "early": early,
            "per_version": dict(zip(per_version["protocol_id"], per_version["n"])), "reference": reference,
            "ref_tables": ref_tables, "ref_counts": ref_counts}


def test_two_versions_of_one_design_are_analysed_together(two_versions):
    s = two_versions
    done = run_cli("analyze", "--warehouse", str(s["db"]), cwd=s["root"])
    assert done.returncode == 0, done.stderr
    ref = s["reference"]
    total = sum(s["per_version"].values())
    assert ref.n_experiments_used == total
    assert f"inputs: {total} experiments used, 0 excluded, {ref.n_jumps_used} accepted jumps" in done.stdout
    pooled = [line for line in done.stdout.splitlines() if line.startswith("pooled ")]
    assert len(pooled) == 1, done.stdout
    for pid, n in s["per_version"].items():
        assert f"{pid} ({n} experiments)" in pooled[0]
    assert "not in this analysis" not in done.stdout

    with Warehouse.open(s["db"]) as wh:
        report = analyze(wh)
        assert report.protocol_id == s["corrected"].protocol_id
        assert {v.protocol_id: v.n_usable for v in report.pooled_versions} == s["per_version"]
        assert report.other_versions == ()
        assert _per_condition(wh) == s["ref_counts"] and sum(s["ref_counts"].values()) == total
        for name in TABLES:
            got, want = _by_code(read_result(wh, name)), _by_code(s["ref_tables"][name])
            pd.testing.assert_frame_equal(got, want, obj=name)
        t4 = read_result(wh, "table4_savings")
        assert t4["savings_pct"].notna().all() and (t4["n_ad"] + t4["n_ce"]).sum() == total
        assert not analysis_is_stale(wh)
        energy = report_sql.energy_by_condition(wh, wh.relations(), report_content_onto(wh, s["corrected"]))
    assert dict(zip(energy["code"], energy["n"])) == s["ref_counts"]
    done = run_cli("report", "--format", "html", "--out", str(s["root"] / "report"), "--warehouse", str(s["db"]),
                   cwd=s["root"])
    assert done.returncode == 0, done.stderr
    html = next((s["root"] / "report").glob("*.html")).read_text(encoding="utf-8")
    assert "The analysis pools the experiments of 2 protocol versions of the same design by condition code" in html


def report_content_onto(wh: Warehouse, protocol: Protocol) -> dict[str, str]:
    """The report's map of stored condition ids onto the analysed version's, as `report.content` makes it."""
    from hopstudy.versions import same_design

    conds = report_sql.conditions(wh, protocol.protocol_id)
    return same_design(conds.to_dict("records"), {pid: frame.to_dict("records") for pid, frame in
                                                    stats_sql.conditions_by_version(wh).items()})[1]


def test_a_changed_decision_on_the_older_version_makes_the_pooled_analysis_stale(two_versions, tmp_path):
    import shutil

    s = two_versions
    db = tmp_path / "two.duckdb"
    shutil.copy(s["db"], db)
    with Warehouse.open(db) as wh:
        first = analyze(wh)
        assert not analysis_is_stale(wh) and first.protocol_id == s["corrected"].protocol_id
        jump = wh.query_df(
            "SELECT j.jump_id FROM jumps j JOIN experiments e USING (experiment_id) JOIN conditions c"
            " USING (condition_id) WHERE c.protocol_id = ? AND j.decision = 'accepted' ORDER BY j.jump_id LIMIT 1",
            [s["first"].protocol_id])["jump_id"].iloc[0]
        decisions.reject(wh, jump, "test", "caught before the apex")
        assert analysis_is_stale(wh)
        again = analyze(wh)
        assert again.n_experiments_used == first.n_experiments_used == sum(s["per_version"].values())
        assert again.n_jumps_used == first.n_jumps_used - 1
        assert not analysis_is_stale(wh)


def test_a_version_of_another_design_is_not_pooled_and_is_named(tmp_path):
    first = _protocol_file(tmp_path / "pilot.toml")
    fewer = _protocol_file(tmp_path / "pilot-one-ad.toml", ad_gains="[150]")
    plan = make_plan(first, DAYS, PER_DAY, "auto", SEED)
    early, _ = _write_sheets(tmp_path / "raw", plan, first, seed=9, split_day=3)
    other = make_plan(fewer, DAYS, PER_DAY, "auto", SEED)
    _, late = _write_sheets(tmp_path / "raw-one-ad", other, fewer, seed=10, split_day=3)
    db = tmp_path / "w.duckdb"
    with Warehouse.open(db) as wh:
        store_plan(wh, first, plan)
        _ingest(wh, first, early, tmp_path / "raw" / "passive.csv")
        store_plan(wh, fewer, other)
        _ingest(wh, fewer, late)
        _review(wh, fewer)
        counts = dict(wh.query_df("SELECT c.protocol_id, count(*) AS n FROM experiments e JOIN conditions c"
                                  " USING (condition_id) GROUP BY 1").itertuples(index=False))
    assert counts.keys() == {first.protocol_id, fewer.protocol_id}
    done = run_cli("analyze", "--warehouse", str(db), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    analysed = first.protocol_id if f"protocol {first.protocol_id}," in done.stdout else fewer.protocol_id
    left = fewer.protocol_id if analysed == first.protocol_id else first.protocol_id
    assert f"inputs: {counts[analysed]} experiments used, 0 excluded" in done.stdout
    named = [line for line in done.stdout.splitlines() if line.startswith("not in this analysis")]
    assert named == [f"not in this analysis: {counts[left]} experiments ({counts[left]} usable) of protocol version"
                     f" {left}, another design: " + (
                         "2 of this design's condition(s) missing (R38-G400-AD100, R51-G400-AD100)"
                         if analysed == first.protocol_id else
                         "2 condition(s) not in this design (R38-G400-AD100, R51-G400-AD100)")], done.stdout
    assert not any(line.startswith("pooled ") for line in done.stdout.splitlines())
    with Warehouse.open(db) as wh:
        report = analyze(wh)
        assert [(v.protocol_id, v.n_experiments) for v in report.other_versions] == [(left, counts[left])]
        assert [v.protocol_id for v in report.pooled_versions] == [analysed]
        assert sum(_per_condition(wh).values()) == counts[analysed]
    done = run_cli("report", "--format", "html", "--out", str(tmp_path / "report"), "--warehouse", str(db),
                   cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    html = next((tmp_path / "report").glob("*.html")).read_text(encoding="utf-8")
    assert f"Not in this analysis: {counts[left]} experiments of protocol version {left} (another design: " in html


def test_predict_calibrates_on_the_ce_experiments_of_both_versions(two_versions, tmp_path):
    """A prediction of the corrected version is calibrated on the measured CE means of every experiment of
    the design, both versions', as `analyze` pools them (simulated joules 0 here, so each offset is the
    measured mean over feet of the CE conditions' means)."""
    import shutil

    from hopstudy.predict import calibrate_run

    s = two_versions
    db = tmp_path / "two.duckdb"
    shutil.copy(s["db"], db)
    conds = pd.DataFrame([c.__dict__ for c in s["corrected"].conditions()])
    pred = conds.assign(run_id="predict-test", joules=0.0, status="ok",
                        ad_coefficient_kg_per_s=conds["ad_coefficient_kg_per_s"].fillna(0.0))
    with Warehouse.open(db) as wh:
        offsets = calibrate_run(wh, pred)
        ce = wh.query_df("SELECT c.protocol_id, c.code, c.foot_radius_m, c.extension_stiffness_n_per_m AS k, e.joules_per_jump"
                         " FROM experiments e JOIN conditions c USING (condition_id)"
                         " WHERE c.controller = 'CE' AND e.status = 'ok'")
    assert ce["foot_radius_m"].nunique() == 2 and (ce.groupby("code")["protocol_id"].nunique() == 2).any()
    per_code = ce.groupby(["k", "code"])["joules_per_jump"].mean()
    want = per_code.groupby(level="k").mean()
    assert offsets.keys() == set(want.index)
    for k, mean in want.items():
        assert offsets[k] == pytest.approx(mean, rel=1e-12, abs=0)
