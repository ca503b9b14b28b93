"""Two studies in one warehouse: a lab plans its next study (another design, the same experiment ids
D01-E01, ...) and then corrects a sheet of the first. The corrected sheet stays with the plan its rows
were recorded against, its runs do not count as runs of the other study's plan, and a sheet of a newer
version of the same design keeps its own version.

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


@pytest.fixture(scope="module")
def both_run(two_studies, tmp_path_factory) -> dict:
    """The same warehouse after the soft-springs study ran too: more of its experiments than the pilot's."""
    s = two_studies
    root = tmp_path_factory.mktemp("both_run")
    db = root / "lab.duckdb"
    db.write_bytes(s["db"].read_bytes())
    write_study(root / "b", s["plan_b"], s["second"], seed=5, pot_duration_s=None, damage_every=0, charger_share=0.0,
                workers=1)
    wh = Warehouse.open(db)
    try:
        report = ingest_paths(wh, [root / "b" / "sheet.csv"])
        assert not report.unplanned_runs and not report.missing_planned
    finally:
        wh.close()
    (root / "pilot.toml").write_bytes((s["root"] / "pilot.toml").read_bytes())
    return {**s, "db": db, "root": root}


def test_analyze_follows_the_named_protocol_and_the_report_shows_only_its_design(both_run):
    from test_protocol_versions import report_content_onto

    from hopstudy.store import report_sql

    s = both_run
    pilot, second = s["pilot"], s["second"]
    done = run_cli("analyze", "--warehouse", str(s["db"]), cwd=s["root"])
    assert done.returncode == 0, done.stderr
    assert f"(protocol {second.protocol_id}," in done.stdout  # the study most usable experiments belong to

    done = run_cli("analyze", "--protocol", str(s["root"] / "pilot.toml"), "--warehouse", str(s["db"]), cwd=s["root"])
    assert done.returncode == 0, done.stderr
    assert f"(protocol {pilot.protocol_id}," in done.stdout
    assert "inputs: 24 experiments used, 0 excluded" in done.stdout
    assert f"not in this analysis: 64 experiments (64 usable) of protocol version {second.protocol_id}," in done.stdout

    wh = Warehouse.open(s["db"], read_only=True)
    try:
        onto = report_content_onto(wh, pilot)
        known = set(wh.relations())
        energy = report_sql.energy_by_condition(wh, known, onto)
    finally:
        wh.close()
    pilot_codes = {c.code for c in pilot.conditions()}
    assert set(energy["code"]) == pilot_codes  # fig. 4 draws the pilot's conditions, not the next study's
    assert energy["n"].sum() == 24

    done = run_cli("report", "--format", "html", "--out", str(s["root"] / "report"), "--warehouse", str(s["db"]),
                   cwd=s["root"])
    assert done.returncode == 0, done.stderr
    html = next((s["root"] / "report").glob("*.html")).read_text(encoding="utf-8")
    assert pilot.protocol_id in html
    assert "R38-G250-CE" not in html  # a condition of the soft-springs study only
