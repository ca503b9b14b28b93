"""Two designs in one warehouse: a lab plans its next study (another design, the same experiment ids
D01-E01, ...) and then corrects a sheet of the first. The corrected sheet stays with the plan its rows
were recorded against, its runs do not count as runs of the other study's plan, the next study's sheet
reusing the ids is refused (experiment and jump ids are the warehouse's; `plan` warns of it), and a
sheet of a newer version of the same design keeps its own version. A design changed mid-study is
analysed one design at a time (`analyze --protocol`), the report showing that design only.

Built from generated studies in the real raw formats, ingested through the real `hopstudy ingest` into
real DuckDB files."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest
from conftest import ROOT, run_cli
from test_protocol_versions import _protocol_file

from hopstudy.ingest_stage import ingest_paths
from hopstudy.plan import make_plan, store_plan
from hopstudy.protocol import load_protocol
from hopstudy.store.db import Warehouse
from hopstudy.store.plan_sql import plan_vs_actual
from hopstudy.synth.study import write_study

SECOND = ROOT / "hopstudy" / "data" / "sand-soft-springs.toml"


def _correct_charge(sheet: Path, experiment_id: str, add_mah: float) -> float:
    """Add to one row's charged_mah (a transcription error found later); returns the new value."""
    rows = list(csv.DictReader(io.StringIO(sheet.read_text(encoding="utf-8"))))
    row = next(r for r in rows if r["experiment_id"] == experiment_id)
    row["charged_mah"] = f"{float(row['charged_mah']) + add_mah:g}"
    buf = io.StringIO()
    writer = csv.DictWriter(buf, list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    sheet.write_text(buf.getvalue(), encoding="utf-8")
    return float(row["charged_mah"])


def _rows(db: Path) -> dict[str, tuple]:
    wh = Warehouse.open(db, read_only=True)
    try:
        got = wh.con.execute("SELECT experiment_id, plan_id, protocol_id, charged_mah, joules_per_jump, status"
                             " FROM experiments ORDER BY experiment_id").fetchall()
    finally:
        wh.close()
    return {r[0]: r[1:] for r in got}


@pytest.fixture(scope="module")
def two_studies(tmp_path_factory) -> dict:
    """The pilot planned, run and ingested; then the soft-springs study planned in the same warehouse."""
    root = tmp_path_factory.mktemp("two_studies")
    pilot = _protocol_file(root / "pilot.toml")
    plan_a = make_plan(pilot, 4, 6, "auto", seed=1)
    write_study(root / "a", plan_a, pilot, seed=3, pot_duration_s=None, damage_every=0, charger_share=0.0, workers=1)
    db = root / "lab.duckdb"
    wh = Warehouse.open(db)
    try:
        store_plan(wh, pilot, plan_a)
        ingest_paths(wh, [root / "a" / "passive.csv", root / "a" / "sheet.csv"])
        second = load_protocol(SECOND)
        plan_b = make_plan(second, 8, 8, "auto", seed=2)
        store_plan(wh, second, plan_b)
    finally:
        wh.close()
    shared = sorted(set(plan_a.slots["experiment_id"]) & set(plan_b.slots["experiment_id"]))
    assert len(shared) == 24  # the next study reuses every id of the pilot
    return {"root": root, "db": db, "pilot": pilot, "second": second, "plan_a": plan_a, "plan_b": plan_b}


def test_a_sheet_corrected_after_another_study_was_planned_stays_with_its_plan(two_studies, tmp_path):
    s = two_studies
    db = tmp_path / "lab.duckdb"  # a copy: the module's warehouse stays as it was
    db.write_bytes(s["db"].read_bytes())
    sheet = s["root"] / "a" / "sheet.csv"  # corrected where it was ingested from
    as_ingested = sheet.read_bytes()
    before = _rows(db)
    assert {r[0] for r in before.values()} == {s["plan_a"].plan_id}
    new_mah = _correct_charge(sheet, "D02-E03", 3)
    try:
        done = run_cli("ingest", str(sheet), "--warehouse", str(db), cwd=tmp_path)
    finally:
        sheet.write_bytes(as_ingested)
    assert done.returncode == 0, done.stderr
    assert "not a condition of the protocol" not in done.stderr + done.stdout
    assert "changed: D02-E03" in done.stdout, done.stdout
    assert "planned but not run" not in done.stdout  # the pilot is complete; the next study has not begun

    after = _rows(db)
    assert set(after) == set(before)
    for exp, (plan_id, protocol_id, mah, joules, status) in after.items():
        assert plan_id == s["plan_a"].plan_id and protocol_id == s["pilot"].protocol_id
        if exp != "D02-E03":
            assert (mah, joules, status) == before[exp][2:]
    old_mah, old_joules = before["D02-E03"][2:4]
    mah, joules = after["D02-E03"][2:4]
    assert mah == pytest.approx(new_mah) and mah - old_mah == pytest.approx(3)
    # joules per jump = (charged - passive) x 3.6 x V / jumps: the 3 mAh added give 3 x 3.6 x V / jumps more
    volts = s["pilot"].battery.conversion_voltage_v
    assert joules - old_joules == pytest.approx(3 * 3.6 * volts / 25, rel=1e-9)


def test_runs_of_one_study_are_not_runs_of_the_other_studys_plan(two_studies):
    s = two_studies
    wh = Warehouse.open(s["db"], read_only=True)
    try:
        newest = plan_vs_actual(wh)
        pilot = plan_vs_actual(wh, s["plan_a"].plan_id)
    finally:
        wh.close()
    assert set(newest["plan_id"]) == {s["plan_b"].plan_id}
    assert (newest["status"] == "missing").all()  # not one run of the soft-springs study yet
    assert len(newest) == len(s["plan_b"].slots)
    assert set(pilot["status"]) <= {"ran", "reordered"} and len(pilot) == len(s["plan_a"].slots)

    done = run_cli("status", "--warehouse", str(s["db"]))
    assert done.returncode == 0, done.stderr


def test_an_early_sheet_corrected_after_a_new_version_keeps_its_version(tmp_path):
    """Day 1 under the pilot, the title corrected and the study planned anew: correcting day 1's sheet
    later keeps its experiments under the version they ran under, and the new version's plan still counts
    them as run (same design)."""
    first = _protocol_file(tmp_path / "pilot.toml")
    corrected = _protocol_file(tmp_path / "pilot-corrected.toml", title="Active damping vs CE on 3.4 mm glass beads")
    plan = make_plan(first, 4, 6, "auto", seed=4)
    write_study(tmp_path / "raw", plan, first, seed=9, pot_duration_s=None, damage_every=0, charger_share=0.0,
                workers=1)
    sheet = tmp_path / "raw" / "sheet.csv"
    rows = list(csv.DictReader(io.StringIO(sheet.read_text(encoding="utf-8"))))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(r for r in rows if r["experiment_id"].startswith("D01-"))
    sheet.write_text(buf.getvalue(), encoding="utf-8")
    db = tmp_path / "lab.duckdb"
    wh = Warehouse.open(db)
    try:
        store_plan(wh, first, plan)
        ingest_paths(wh, [tmp_path / "raw" / "passive.csv", sheet])
        again = make_plan(corrected, 4, 6, "auto", seed=4)
        store_plan(wh, corrected, again)
    finally:
        wh.close()
    _correct_charge(sheet, "D01-E02", 2)

    done = run_cli("ingest", str(sheet), "--warehouse", str(db), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "changed: D01-E02" in done.stdout, done.stdout
    after = _rows(db)
    assert len(after) == 6
    assert {(r[0], r[1]) for r in after.values()} == {(plan.plan_id, first.protocol_id)}

    wh = Warehouse.open(db, read_only=True)
    try:
        newest = plan_vs_actual(wh)
    finally:
        wh.close()
    assert set(newest["plan_id"]) == {again.plan_id}
    day1 = newest[newest["day"] == 1]
    assert set(day1["status"]) <= {"ran", "reordered"} and len(day1) == 6
    assert (newest.loc[newest["day"] > 1, "status"] == "missing").all()


def test_another_studys_sheet_reusing_the_ids_is_refused_and_writes_nothing(two_studies, tmp_path):
    """The next study's sheet names D01-E01, ... again: its rows are refused, each naming the pilot's run,
    and the warehouse is as it was (its pot logs and jumps would otherwise be taken for the pilot's)."""
    s = two_studies
    db = tmp_path / "lab.duckdb"
    db.write_bytes(s["db"].read_bytes())
    write_study(tmp_path / "b", s["plan_b"], s["second"], seed=5, pot_duration_s=None, damage_every=0,
                charger_share=0.0, workers=1)
    before = _rows(db)
    done = run_cli("ingest", str(tmp_path / "b" / "sheet.csv"), "--warehouse", str(db), cwd=tmp_path)
    assert done.returncode == 1
    first = next(line for line in done.stderr.splitlines() if line.startswith("error:"))
    assert first == (f"error: {tmp_path / 'b' / 'sheet.csv'}:2: experiment D01-E01 is already a run of another study"
                     f" ({s['root'] / 'a' / 'sheet.csv'} line 2, protocol version {s['pilot'].protocol_id}, another"
                     " design): experiment and jump ids are the warehouse's, so another study needs its own warehouse"
                     " (--warehouse FILE on plan, ingest and every later command)")
    assert _rows(db) == before


def test_analyze_follows_the_named_protocol_and_the_report_shows_only_its_design(tmp_path):
    """A pilot whose design changed mid-study (an AD gain dropped: another design, planned anew): days 1-2
    ran under the first design, day 4 under the second (day 3 not run). `analyze` follows the version most usable
    experiments belong to unless --protocol names one; the report then shows that design only."""
    from test_protocol_versions import _write_sheets, report_content_onto

    from hopstudy.store import report_sql

    first = _protocol_file(tmp_path / "pilot.toml")
    fewer = _protocol_file(tmp_path / "pilot-one-ad.toml", ad_gains="[150]")
    plan = make_plan(first, 4, 6, "auto", 4)
    early, _ = _write_sheets(tmp_path / "raw", plan, first, seed=9, split_day=3)
    other = make_plan(fewer, 4, 6, "auto", 4)
    _, late = _write_sheets(tmp_path / "raw-one-ad", other, fewer, seed=10, split_day=4)
    db = tmp_path / "lab.duckdb"
    wh = Warehouse.open(db)
    try:
        store_plan(wh, first, plan)
        ingest_paths(wh, [early, tmp_path / "raw" / "passive.csv"])
        store_plan(wh, fewer, other)
        ingest_paths(wh, [late])
        n_first, n_fewer = (wh.con.execute("SELECT count(*) FROM experiments WHERE protocol_id = ?", [p.protocol_id])
                            .fetchone()[0] for p in (first, fewer))
    finally:
        wh.close()
    assert n_first > n_fewer > 0

    done = run_cli("analyze", "--protocol", str(tmp_path / "pilot-one-ad.toml"), "--warehouse", str(db), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"(protocol {fewer.protocol_id}," in done.stdout
    assert f"inputs: {n_fewer} experiments used, 0 excluded" in done.stdout
    assert f"not in this analysis: {n_first} experiments ({n_first} usable) of protocol version {first.protocol_id},"\
        in done.stdout

    wh = Warehouse.open(db, read_only=True)
    try:
        energy = report_sql.energy_by_condition(wh, wh.relations(), report_content_onto(wh, fewer))
    finally:
        wh.close()
    assert set(energy["code"]) <= {c.code for c in fewer.conditions()}  # fig. 4: not the first design's AD100
    assert energy["n"].sum() == n_fewer

    done = run_cli("report", "--format", "html", "--out", str(tmp_path / "report"), "--warehouse", str(db),
                   cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    html = next((tmp_path / "report").glob("*.html")).read_text(encoding="utf-8")
    assert f"Not in this analysis: {n_first} experiments of protocol version {first.protocol_id}" in html
    assert "Table 1. Does the AD coefficient matter? Not testable: the design has 1 AD coefficient" in html

    done = run_cli("analyze", "--warehouse", str(db), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"(protocol {first.protocol_id}," in done.stdout  # without --protocol: most usable experiments


def test_planning_another_design_over_ids_that_ran_warns(two_studies, tmp_path):
    s = two_studies
    db = tmp_path / "lab.duckdb"
    db.write_bytes(s["db"].read_bytes())
    done = run_cli("plan", str(SECOND), "--days", "8", "--per-day", "8", "--seed", "3", "--warehouse", str(db),
                   cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if line.startswith("warning:")]
    expected = ("warning: 24 of this plan's experiment ids already ran under another design (D01-E01, D01-E02,"
                f" D01-E03, ...: protocol version {s['pilot'].protocol_id}); sheet rows naming them will be refused in"
                " this warehouse: plan another study into its own (--warehouse FILE), or run only the days whose ids"
                " are free")
    assert warnings == [expected]
    done = run_cli("plan", str(SECOND), "--days", "8", "--per-day", "8", "--seed", "3",
                   "--warehouse", str(tmp_path / "soft-springs.duckdb"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "warning:" not in done.stderr
