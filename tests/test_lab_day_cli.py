"""The lab's day through the real CLI: the warehouse is found (never made by accident), and every error
of a file is shown at once with what to do about it."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import PROTOCOL_PATH, run_cli

from hopstudy.store.db import Warehouse

NO_ENV = {"HOPSTUDY_WAREHOUSE": ""}  # the tests find the warehouse themselves, whatever the caller's shell says
SHEET_COLUMNS = ("experiment_id", "date", "charged_mah", "starts", "jumps", "duration_min", "notes", "code")


def cli(*args: str, cwd: Path, env: dict | None = None):
    return run_cli(*args, cwd=cwd, env={**NO_ENV, **(env or {})})


def files_under(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file())


def write_sheet(path: Path, rows: list[dict], columns: tuple[str, ...] = SHEET_COLUMNS) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [",".join(columns)] + [",".join(str(r.get(c, "")) for c in columns) for r in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def run(exp: str, code: str, **kw) -> dict:
    return {"experiment_id": exp, "date": "2021-03-01", "charged_mah": 110, "starts": 1, "jumps": 25,
            "duration_min": 12, "code": code, **kw}


def write_passive(path: Path) -> Path:
    rows = [f"2021-02-26,{d},{20 + 5.5 * d:.1f}" for d in (20, 24, 30, 40, 50, 60)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("date,duration_min,charged_mah\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> dict:
    """A study folder holding a stored plan (its warehouse at warehouse/hopstudy.duckdb) and a raw/ folder;
    the plan's day-1 slots as {experiment_id: code}."""
    study = tmp_path_factory.mktemp("study")
    res = cli("plan", str(PROTOCOL_PATH), "--days", "20", "--per-day", "12", "--seed", "1", cwd=study)
    assert res.returncode == 0, res.stderr
    wh = study / "warehouse" / "hopstudy.duckdb"
    assert f"warehouse: {Path('warehouse') / 'hopstudy.duckdb'}" in res.stderr.splitlines()
    with Warehouse.open(wh, read_only=True) as w:
        slots = dict(w.con.execute("SELECT s.experiment_id, c.code FROM plan_slots s JOIN conditions c"
                                   " USING (condition_id) WHERE s.day = 1 ORDER BY s.slot").fetchall())
        codes = [r[0] for r in w.con.execute("SELECT code FROM conditions ORDER BY code").fetchall()]
    return {"study": study, "wh": wh, "slots": slots, "codes": codes}


def copy_study(planned: dict, tmp_path: Path) -> Path:
    """A private copy of the planned study (tests that ingest must not see each other's rows)."""
    study = tmp_path / "study"
    (study / "warehouse").mkdir(parents=True)
    (study / "warehouse" / "hopstudy.duckdb").write_bytes(planned["wh"].read_bytes())
    return study


def experiments(wh: Path) -> list[tuple]:
    with Warehouse.open(wh, read_only=True) as w:
        return w.con.execute("SELECT experiment_id, line_no FROM experiments ORDER BY line_no").fetchall()


# -- the warehouse is found, never made by accident ---------------------------------------------------

def test_ingest_run_inside_the_raw_folder_uses_the_study_warehouse_and_makes_nothing_there(planned, tmp_path):
    study = copy_study(planned, tmp_path)
    day = study / "raw" / "2021-03-01"
    (e1, c1), (e2, c2) = list(planned["slots"].items())[:2]
    write_sheet(day / "sheet.csv", [run(e1, c1), run(e2, c2)])
    res = cli("ingest", "sheet.csv", cwd=day)
    assert res.returncode == 0, res.stderr
    used = study / "warehouse" / "hopstudy.duckdb"
    assert res.stdout.splitlines()[-1] == f"summary: 1 ingested, 0 refused (warehouse: {used})"
    assert files_under(study / "raw") == [day / "sheet.csv"]
    assert [e for e, _ in experiments(used)] == [e1, e2]
    # status, sql and jumps from deeper still find it
    res = cli("sql", "SELECT count(*) AS n FROM experiments", "--format", "csv", cwd=day)
    assert res.returncode == 0 and res.stdout == "n\n2\n" and f"warehouse: {used}" in res.stderr


def test_plan_inside_a_raw_folder_with_no_study_warehouse_is_refused_and_makes_nothing(tmp_path):
    day = tmp_path / "lab" / "raw" / "2021-03-01"
    day.mkdir(parents=True)
    res = cli("plan", str(PROTOCOL_PATH), "--days", "20", "--per-day", "12", cwd=day)
    assert res.returncode == 1
    assert res.stderr.strip().count("\n") == 0
    assert f"inside the raw folder {tmp_path / 'lab' / 'raw'}" in res.stderr and "--warehouse" in res.stderr
    assert files_under(tmp_path) == []


def test_a_plan_that_fails_leaves_no_warehouse_behind(tmp_path):
    res = cli("plan", str(PROTOCOL_PATH), "--days", "3", "--per-day", "6", cwd=tmp_path)
    assert res.returncode == 1 and "plan infeasible" in res.stderr
    res = cli("plan", str(PROTOCOL_PATH), "--days", "3", "--per-day", "6", "--warehouse", "a/b/w.duckdb", cwd=tmp_path)
    assert res.returncode == 1 and "plan infeasible" in res.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [("ingest", "sheet.csv"), ("jumps",), ("report", "--format", "html"),
                                  ("status",), ("sql", "SELECT 1"), ("review", "--list"), ("analyze",)])
def test_every_command_but_plan_refuses_a_missing_warehouse_naming_the_path(tmp_path, args):
    (tmp_path / "sheet.csv").write_text("experiment_id,date,starts,jumps,duration_min\n", encoding="utf-8")
    res = cli(*args, cwd=tmp_path)
    assert res.returncode == 1
    assert res.stderr.strip().count("\n") == 0, res.stderr
    assert res.stderr.startswith(f"error: no warehouse at {tmp_path / 'warehouse' / 'hopstudy.duckdb'}")
    assert "--warehouse" in res.stderr and "HOPSTUDY_WAREHOUSE" in res.stderr and "hopstudy plan" in res.stderr
    assert files_under(tmp_path) == [tmp_path / "sheet.csv"]


def test_a_warehouse_named_by_option_or_environment_is_not_made_either(tmp_path):
    named = tmp_path / "elsewhere" / "w.duckdb"
    res = cli("status", "--warehouse", str(named), cwd=tmp_path)
    assert res.returncode == 1 and f"no warehouse at {named} (--warehouse)" in res.stderr
    res = cli("jumps", cwd=tmp_path, env={"HOPSTUDY_WAREHOUSE": str(named)})
    assert res.returncode == 1 and f"no warehouse at {named} (HOPSTUDY_WAREHOUSE)" in res.stderr
    assert not (tmp_path / "elsewhere").exists()


def test_report_and_jumps_with_nothing_ingested_say_so_and_fail(planned, tmp_path):
    study = copy_study(planned, tmp_path)
    res = cli("report", "--format", "html", "--out", str(tmp_path / "out"), cwd=study)
    assert res.returncode == 1
    assert "nothing to report: no experiment run is ingested" in res.stderr and "hopstudy ingest" in res.stderr
    assert not (tmp_path / "out").exists()
    res = cli("jumps", cwd=study)
    assert res.returncode == 1 and "nothing to segment: no pot log is ingested" in res.stderr
    assert "nan" not in res.stdout + res.stderr and "samples/s" not in res.stdout


# -- all errors at once ----------------------------------------------------------------------------

def test_a_protocol_with_two_mistakes_shows_both(tmp_path):
    text = PROTOCOL_PATH.read_text(encoding="utf-8")
    assert "start_mark_m = 0.42" in text and "foot_radius_m = [0.051, 0.038]" in text
    bad = tmp_path / "p.toml"
    bad.write_text(text.replace("start_mark_m = 0.42", "start_mark_m = 42").replace(
        "foot_radius_m = [0.051, 0.038]", "foot_radius_m = [51, 38]"), encoding="utf-8")
    for args in (("protocol", "check", str(bad)), ("plan", str(bad), "--days", "20", "--per-day", "12")):
        res = cli(*args, cwd=tmp_path)
        assert res.returncode == 1
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 2 and "more)" not in res.stderr, res.stderr
        assert lines[0].startswith(f"error: {bad}: field factors.foot_radius_m: foot_radius_m = 51.0 is outside")
        assert lines[1].startswith(f"error: {bad}: field experiment.start_mark_m: start_mark_m = 42.0 is outside")
    assert files_under(tmp_path) == [bad]


def test_typos_get_did_you_mean_and_every_bad_row_is_listed_with_nothing_stored(planned, tmp_path):
    study = copy_study(planned, tmp_path)
    (e1, c1), (e2, c2), (e3, c3) = list(planned["slots"].items())[:3]
    typo_id = e2.replace("-E0", "-E")          # D01-E02 written D01-E2
    typo_code = c3[:-1] if c3[-1].isdigit() else c3[:-1] + "X"  # one character off the planned code
    assert typo_id != e2 and typo_code not in planned["codes"]
    sheet = write_sheet(study / "raw" / "d1" / "sheet.csv", [
        run(e1, c1),
        run(typo_id, c2),
        run(e3, typo_code),
        run("D01-X1", "R99-G1-CE", notes="unplanned: spare battery test"),
        run("D01-X2", "", notes="unplanned: extra control"),
        run(e1, c1, starts="x"),
    ])
    res = cli("ingest", str(sheet), cwd=study)
    assert res.returncode == 1
    errors = {int(line.split(":")[2]): line for line in res.stderr.splitlines()
              if line.startswith(f"error: {sheet}:")}
    assert sorted(errors) == [3, 4, 5, 6, 7], res.stderr  # every bad row, the reader's and the plan's, in line order
    assert errors[7].endswith("starts 'x' is not a whole number")
    assert errors[3].endswith(f"experiment {typo_id} is not in the plan; did you mean {e2}?")
    assert f"code {typo_code} is not a condition of the protocol; did you mean {c3}" in errors[4]
    assert "unplanned" not in errors[4]
    assert "code R99-G1-CE is not a condition of the protocol" in errors[5]
    assert "an unplanned run must name its condition in the code column" in errors[6]
    assert all(code in errors[6] for code in planned["codes"])
    assert "refused" in res.stdout and "summary: 0 refused" not in res.stdout
    assert experiments(study / "warehouse" / "hopstudy.duckdb") == []


def test_multi_file_ingest_goes_on_past_a_bad_file_and_ends_with_a_summary(planned, tmp_path):
    study = copy_study(planned, tmp_path)
    (e1, c1), (e2, c2) = list(planned["slots"].items())[:2]
    passive = write_passive(study / "raw" / "cal" / "passive.csv")
    bad = write_sheet(study / "raw" / "d1" / "sheet.csv", [run(e1, c1)],
                      columns=tuple(c for c in SHEET_COLUMNS if c != "jumps"))
    good = write_sheet(study / "raw" / "d2" / "sheet.csv", [run(e2, c2)])
    res = cli("ingest", str(bad), str(passive), str(good), cwd=study)
    assert res.returncode == 1
    out = res.stdout.splitlines()
    assert any(line.startswith("ingested    passive") and line.split()[3] == str(passive) for line in out)
    assert any(line.startswith("ingested    sheet") and line.split()[3] == str(good) for line in out)
    assert f"refused     {bad}" in out
    assert out[-1] == f"summary: 2 ingested, 1 refused (warehouse: {Path('warehouse') / 'hopstudy.duckdb'})"
    assert f"error: {bad}:1: experiment sheet header lacks column(s) jumps" in res.stderr.splitlines()
    assert [line for line in res.stderr.splitlines() if line.startswith("error:")] == [
        f"error: {bad}:1: experiment sheet header lacks column(s) jumps"]
    assert [e for e, _ in experiments(study / "warehouse" / "hopstudy.duckdb")] == [e2]
    write_sheet(bad, [run(e1, c1)])
    res = cli("ingest", str(bad), str(passive), str(good), cwd=study)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[-1].startswith("summary: 1 ingested, 2 unchanged, 0 refused (warehouse: ")
    assert sorted(e for e, _ in experiments(study / "warehouse" / "hopstudy.duckdb")) == sorted([e1, e2])


def test_the_readers_list_every_bad_row_in_line_order():
    from hopstudy.errors import HopstudyError
    from hopstudy.ingest.passive import read_passive
    from hopstudy.ingest.sheet import read_sheet

    sheet = (b"experiment_id,date,starts,jumps,duration_min\n"
             b"D01-E01,2021-03-01,1,25,12\n"
             b"D01-E02,March 1,1,25,12\n"
             b"D01-E03,2021-03-01,1,25\n"
             b"D01-E04,2021-03-01,0,25,12\n")
    with pytest.raises(HopstudyError) as exc:
        read_sheet(sheet, "s.csv")
    assert str(exc.value).splitlines() == ["s.csv:3: date 'March 1' is not an ISO date (YYYY-MM-DD)",
                                           "s.csv:4: 4 fields, the header has 5",
                                           "s.csv:5: starts must be at least 1, got 0"]
    passive = b"date,duration_min,charged_mah\n2021-02-26,x,130\n2021-02-26,20,\n2021-02-26,30,185\n"
    with pytest.raises(HopstudyError) as exc:
        read_passive(passive, "p.csv")
    assert str(exc.value).splitlines() == ["p.csv:2: duration_min 'x' is not a number",
                                           "p.csv:3: neither charged_mah nor charger_log is given"]
