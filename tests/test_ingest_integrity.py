"""Ingest integrity: one charger log backs one run, the same run from another sheet is not counted
twice, a superseded pot log's jumps go stale at once, and pot logs that would block segmentation
are refused at ingest. Real files, real DuckDB, the real CLI."""

from __future__ import annotations

import csv
import io
import shutil
from pathlib import Path

import pytest
from conftest import run_cli
from test_ingest_stage import counts, row, small_plan, write_sheet

from hopstudy.analysis import analyze
from hopstudy.errors import HopstudyError
from hopstudy.ingest_stage import ingest_paths
from hopstudy.jumps import segment_all
from hopstudy.plan import make_plan, store_plan
from hopstudy.review import decisions
from hopstudy.runsheet import run_sheet_csv
from hopstudy.store.db import Warehouse
from hopstudy.store.plan_sql import plan_vs_actual
from hopstudy.store.stats_sql import analysis_is_stale, input_hash
from hopstudy.store.status_sql import status_counts
from hopstudy.synth.potlog import parametric_apex_com_m, write_pot_log
from hopstudy.synth.study import write_study


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A generated full-design study, ingested, segmented, reviewed and analysed once."""
    from conftest import PROTOCOL_PATH

    from hopstudy.protocol import load_protocol

    protocol = load_protocol(PROTOCOL_PATH)
    root = tmp_path_factory.mktemp("integrity")
    plan = make_plan(protocol, 20, 12, "auto", 4)
    truth = write_study(root / "raw", plan, protocol, seed=5, pot_duration_s=17.5, pot_jumps=2, pot_every=30,
                        damage_every=0, charger_share=0.3)
    with Warehouse.open(root / "base.duckdb") as wh:
        store_plan(wh, protocol, plan)
        ingest_paths(wh, [root / "raw"], protocol=protocol)
        segment_all(wh, protocol)
        decisions.accept_unflagged(wh, "test")
        analyze(wh, protocol)
    return {"root": root, "truth": truth, "plan": plan, "protocol": protocol}


@pytest.fixture
def lab(study, tmp_path):
    """A fresh copy of the analysed warehouse (the raw files are shared: restore what you change)."""
    db = tmp_path / "w.duckdb"
    shutil.copy(study["root"] / "base.duckdb", db)
    return study | {"db": db}


def sheet_rows(sheet: Path) -> tuple[list[str], list[dict]]:
    """The sheet's rows with charger_log and pot_log made absolute (so a copy elsewhere names the same files,
    ingested with the study's raw folder as --raw-root)."""
    with open(sheet, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    for r in rows:
        for col in ("charger_log", "pot_log"):
            if r[col]:
                r[col] = str((sheet.parent / r[col]).resolve())
    return list(reader.fieldnames), rows


def write_rows(path: Path, columns: list[str], rows: list[dict]) -> Path:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return path


def experiment_counts(wh: Warehouse) -> dict[str, int]:
    return dict(wh.con.execute("SELECT status, count(*) FROM experiments GROUP BY 1").fetchall())


# -- 1. double counting -----------------------------------------------------------------------

def test_copied_sheet_is_the_same_runs_skipped_with_a_warning_and_changes_no_count(lab, tmp_path):
    sheet = lab["truth"].sheet_path
    columns, rows = sheet_rows(sheet)
    copy = write_rows(tmp_path / "sheet-copy.csv", columns, rows)
    with Warehouse.open(lab["db"]) as wh:
        before, hash_before = experiment_counts(wh), input_hash(wh)
    res = run_cli("ingest", str(copy), "--raw-root", str(lab["truth"].out_dir), "--warehouse", str(lab["db"]),
                  cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    first = rows[0]["experiment_id"]
    assert (f"warning: {copy.resolve()}:2: {first} skipped: already ingested from {sheet.resolve()} line 2"
            in res.stdout)
    assert res.stdout.count("skipped: already ingested from") == len(rows)
    with Warehouse.open(lab["db"]) as wh:
        assert experiment_counts(wh) == before and input_hash(wh) == hash_before and not analysis_is_stale(wh)
        assert "repeated" not in set(plan_vs_actual(wh)["status"])
        again = ingest_paths(wh, [copy], raw_root=lab["truth"].out_dir)
        assert again.unchanged == (str(copy.resolve()),) and experiment_counts(wh) == before


def test_filled_in_run_sheet_after_the_sheet_counts_each_run_once(lab, tmp_path):
    """The plan's run sheet (experiment-sheet columns first, plan columns after), filled in from the same runs."""
    columns, rows = sheet_rows(lab["truth"].sheet_path)
    by_id = {r["experiment_id"]: r for r in rows}
    template = list(csv.DictReader(io.StringIO(run_sheet_csv(lab["plan"]))))
    filled = [t | {k: v for k, v in by_id[t["experiment_id"]].items() if k in columns[:11]}
              for t in template if t["experiment_id"] in by_id][:30] + template[30:]
    path = write_rows(tmp_path / "run-sheet.csv", list(template[0].keys()), filled)
    with Warehouse.open(lab["db"]) as wh:
        before = experiment_counts(wh)
        rep = ingest_paths(wh, [path], raw_root=lab["truth"].out_dir)
        assert sum("skipped: already ingested from" in w for w in rep.warnings) == 30
        assert experiment_counts(wh) == before and not analysis_is_stale(wh) and rep.repeated_runs == ()


def test_charger_log_backing_another_sheets_run_is_an_error_and_writes_nothing(lab, tmp_path):
    sheet = lab["truth"].sheet_path
    columns, rows = sheet_rows(sheet)
    line, backed = next((i + 2, r) for i, r in enumerate(rows) if r["charger_log"])
    other = write_rows(tmp_path / "other.csv", columns, [backed | {"starts": str(int(backed["starts"]) + 1)}])
    with Warehouse.open(lab["db"]) as wh:
        before = counts(wh)
        with pytest.raises(HopstudyError) as err:
            ingest_paths(wh, [other], raw_root=lab["truth"].out_dir)
        assert str(err.value) == (f"{other.resolve()}:2: {backed['experiment_id']}: charger log {backed['charger_log']}"
                                  f" already backs experiment {backed['experiment_id']} ({sheet.resolve()} line"
                                  f" {line}); one charger log per experiment run")
        assert counts(wh) == before
    res = run_cli("ingest", str(other), "--raw-root", str(lab["truth"].out_dir), "--warehouse", str(lab["db"]),
                  cwd=tmp_path)
    assert res.returncode == 1 and res.stderr.strip() == f"error: {err.value}"


def test_one_charger_log_on_two_lines_of_a_sheet_is_an_error_naming_both_lines(study, tmp_path, protocol):
    log = next(p for p in (study["truth"].out_dir / "charger").iterdir() if p.suffix == ".txt")
    shutil.copy(log, tmp_path / log.name)
    sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01", mah="", charger_log=log.name),
                                                 row("D01-E02", mah="", charger_log=log.name)])
    with Warehouse.open(tmp_path / "w.duckdb") as wh:
        small_plan(wh, protocol)
        with pytest.raises(HopstudyError) as err:
            ingest_paths(wh, [sheet])
        assert str(err.value) == (f"{sheet.resolve()}:3: D01-E02: charger log {(tmp_path / log.name).resolve()} is"
                                  " already used on line 2 of this sheet (one charger log per experiment run)")
        assert sum(counts(wh).values()) == 0


def test_genuine_repeat_is_ingested_and_reported_as_repeated(lab, tmp_path):
    columns, rows = sheet_rows(lab["truth"].sheet_path)
    again = rows[3] | {"date": "2021-06-01", "charger_log": "", "pot_log": "", "charged_mah": "123.4"}
    extra = write_rows(tmp_path / "extra.csv", columns, [again])
    res = run_cli("ingest", str(extra), "--raw-root", str(lab["truth"].out_dir), "--warehouse", str(lab["db"]),
                  cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    exp = again["experiment_id"]
    assert f"warning: repeated runs (each counted): {exp} x2" in res.stdout
    with Warehouse.open(lab["db"]) as wh:
        pva = plan_vs_actual(wh).set_index("experiment_id")
        assert pva.loc[exp, "status"] == "repeated" and pva.loc[exp, "runs"] == 2
        assert (pva["status"] == "repeated").sum() == 1
        assert wh.con.execute("SELECT list(run ORDER BY run) FROM experiments WHERE experiment_id = ?",
                              [exp]).fetchone()[0] == [1, 2]
        assert analysis_is_stale(wh)
        assert ingest_paths(wh, [extra], raw_root=lab["truth"].out_dir).repeated_runs == (exp,)


# -- 2. a superseded pot log's jumps go stale in the same transaction ---------------------------

def test_new_pot_log_version_hides_its_old_jumps_at_once_and_makes_the_analysis_stale(lab):
    pots = sorted((lab["truth"].out_dir / "pot").iterdir())
    pot = pots[0]
    original = pot.read_bytes()
    with Warehouse.open(lab["db"]) as wh:
        exp, old_sha = wh.con.execute("SELECT experiment_id, source_sha256 FROM pot_logs WHERE path = ?",
                                      [str(pot.resolve())]).fetchone()
        n_old = wh.con.execute("SELECT count(*) FROM jumps WHERE experiment_id = ?", [exp]).fetchone()[0]
        assert n_old > 0 and not analysis_is_stale(wh) and status_counts(wh)["jumps"]["stale_detections"] == 0
        try:
            write_pot_log(pot, exp, apex_com_m=parametric_apex_com_m(2, 7), seed=77, duration_s=17.5)
            assert ingest_paths(wh, [pot]).new_versions == (str(pot.resolve()),)
            assert wh.con.execute("SELECT count(*) FROM jumps WHERE experiment_id = ?", [exp]).fetchone()[0] == 0
            assert status_counts(wh)["jumps"]["stale_detections"] == n_old
            assert analysis_is_stale(wh)
            segment_all(wh, lab["protocol"])
            shas = {r[0] for r in wh.con.execute("SELECT source_sha256 FROM jumps WHERE experiment_id = ?",
                                                 [exp]).fetchall()}
            assert shas and old_sha not in shas
            new_sha = shas.pop()
            pot.write_bytes(original)
            assert ingest_paths(wh, [pot]).new_versions == (str(pot.resolve()),)
            back = wh.con.execute("SELECT source_sha256, count(*) FROM jumps WHERE experiment_id = ? GROUP BY 1",
                                  [exp]).fetchall()
            assert back == [(old_sha, n_old)]
            assert wh.con.execute("SELECT bool_and(stale) FROM jump_detections WHERE source_sha256 = ?",
                                  [new_sha]).fetchone()[0]
        finally:
            pot.write_bytes(original)


# -- 3. pot logs that would block segmentation are refused --------------------------------------

def headerless_pot(path: Path, seed: int = 1) -> Path:
    write_pot_log(path, "D01-E01", apex_com_m=parametric_apex_com_m(1, seed), seed=seed, duration_s=9.0)
    lines = path.read_bytes().split(b"\n")
    path.write_bytes(b"\n".join(x for x in lines if not x.startswith(b"# experiment:")))
    return path


def test_pot_log_with_no_experiment_id_is_refused_naming_file_and_line(tmp_path):
    pot = headerless_pot(tmp_path / "anon.pot")
    header_lines = next(i for i, x in enumerate(pot.read_bytes().split(b"\n"), 1) if x.startswith(b"seq,"))
    expected = (f"{pot.resolve()}:{header_lines}: no experiment id: give `# experiment:` in the header"
                " or --experiment")
    db = tmp_path / "w.duckdb"
    with Warehouse.open(db) as wh:
        with pytest.raises(HopstudyError) as err:
            ingest_paths(wh, [pot])
        assert str(err.value) == expected and sum(counts(wh).values()) == 0
    res = run_cli("ingest", str(pot), "--warehouse", str(db), cwd=tmp_path)
    assert res.returncode == 1 and res.stderr.strip() == f"error: {expected}"
    res = run_cli("ingest", str(pot), "--experiment", "D01-E01", "--warehouse", str(db), cwd=tmp_path)
    assert res.returncode == 0 and "ingested    pot" in res.stdout


def test_same_bytes_with_another_experiment_id_is_an_error_naming_the_stored_one(tmp_path):
    pot = headerless_pot(tmp_path / "anon.pot")
    db = tmp_path / "w.duckdb"
    Warehouse.open(db).close()  # the study's warehouse (from the command line only `plan` makes one)
    assert run_cli("ingest", str(pot), "--experiment", "D01-E01", "--warehouse", str(db)).returncode == 0
    res = run_cli("ingest", str(pot), "--experiment", "D01-E02", "--warehouse", str(db))
    expected = f"{pot.resolve()}: these bytes are already ingested for experiment D01-E01, not D01-E02"
    assert res.returncode == 1 and res.stderr.strip() == f"error: {expected}"
    with Warehouse.open(db) as wh:
        with pytest.raises(HopstudyError) as err:
            ingest_paths(wh, [pot], experiment_id="D01-E02")
        assert str(err.value) == expected
        assert ingest_paths(wh, [pot], experiment_id="D01-E01").unchanged == (str(pot.resolve()),)
        assert wh.con.execute("SELECT list(experiment_id) FROM raw_files").fetchone()[0] == ["D01-E01"]


def test_second_pot_log_for_an_experiment_is_refused_until_it_replaces_the_first(tmp_path, protocol):
    first = tmp_path / "D01-E01.pot"
    write_pot_log(first, "D01-E01", apex_com_m=parametric_apex_com_m(1, 1), seed=1, duration_s=9.0)
    second = tmp_path / "D01-E01-retake.pot"
    write_pot_log(second, "D01-E01", apex_com_m=parametric_apex_com_m(1, 2), seed=2, duration_s=9.0)
    db = tmp_path / "w.duckdb"
    Warehouse.open(db).close()  # the study's warehouse (from the command line only `plan` makes one)
    assert run_cli("ingest", str(first), "--warehouse", str(db)).returncode == 0
    res = run_cli("ingest", str(second), "--warehouse", str(db))
    reason = (f"experiment D01-E01 already has pot log {first.resolve()}; to replace it, put the new bytes at"
              f" {first.resolve()} and ingest that (a new version); another study's log belongs in that study's own"
              " warehouse")
    assert res.returncode == 1 and res.stderr.strip() == f"error: {second.resolve()}: {reason}"
    with Warehouse.open(db) as wh:
        small_plan(wh, protocol)
        before = counts(wh)
        sheet = write_sheet(tmp_path / "sheet.csv", [row("D01-E01", pot_log=second.name)])
        with pytest.raises(HopstudyError) as err:
            ingest_paths(wh, [sheet])
        assert str(err.value) == f"{sheet.resolve()}:2: pot log {second.resolve()}: {reason}"
        assert counts(wh) == before
        shutil.copy(second, first)
        assert ingest_paths(wh, [first]).new_versions == (str(first.resolve()),)
        assert segment_all(wh, protocol).n_logs == 1
