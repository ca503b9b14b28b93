"""How a command starts: an ingest's read-ahead begun from the raw command line before typer loads and
taken over by the ingest, and output written exactly as given (file names are never read as markup)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hopstudy.cli import early_ingest
from hopstudy.pipeline import open_warehouse
from hopstudy.synth.potlog import parametric_apex_com_m, write_pot_log
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("args", "expected"), [
    (["ingest", "a.pot", "b.pot"], (["a.pot", "b.pot"], None, None)),
    (["--debug", "ingest", "a.pot", "--kind", "pot", "--experiment=D01-E01", "--warehouse", "w.duckdb", "b.pot"],
     (["a.pot", "b.pot"], "pot", "D01-E01")),
    (["ingest", "--protocol", "p.toml", "--raw-root=raw", "sheet.csv"], (["sheet.csv"], None, None)),
    (["ingest", "--", "-odd.pot", "--kind"], (["-odd.pot", "--kind"], None, None)),
    (["ingest", "--warehouse", "a.pot"], None),  # the only word is --warehouse's value: no path
    (["ingest", "a.pot", "--help"], None),
    (["ingest", "a.pot", "--kind"], None),  # a value missing: typer says so
    (["ingest", "a.pot", "--kind", "pot", "--kind", "sheet"], None),
    (["ingest", "a.pot", "--verbose"], None),  # not an option of ingest: typer says so
    (["ingest", "a.pot", "-k", "pot"], None),
])
def test_the_ingest_command_line_is_read_early_only_when_its_reading_is_sure(args, expected):
    assert early_ingest(args) == expected


@pytest.fixture(scope="module")
def pot_log(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("start")
    log = root / "D01-E01.pot"
    write_pot_log(log, "D01-E01", apex_com_m=parametric_apex_com_m(3, 1), seed=1, duration_s=30.0)
    return log


PROBE = """import json, sys
from hopstudy.ingest import ahead
made = []
init = ahead.ReadAhead.__init__
def counted(self, jobs, *a, **k):
    made.append([str(p) for p, _ in jobs])
    init(self, jobs, *a, **k)
ahead.ReadAhead.__init__ = counted
take = ahead.ReadAhead.resume
taken = []
def resumed(self, *a, **k):
    out = take(self, *a, **k)
    taken.append(out is self)
    return out
ahead.ReadAhead.resume = resumed
from hopstudy.cli import main
sys.argv = ['hopstudy', *json.loads(sys.argv[1])]
code = 0
try:
    main()
except SystemExit as exc:
    code = exc.code
print(json.dumps({"made": made, "taken": taken, "left": len(ahead._started), "code": code}))
"""


def _probe(args: list[str], cwd: Path) -> dict:
    run = subprocess.run([sys.executable, "-c", PROBE, json.dumps(args)], cwd=cwd, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120, check=True)
    return {**json.loads(run.stdout.splitlines()[-1]), "stdout": run.stdout, "stderr": run.stderr}


def test_the_ingest_takes_over_the_read_ahead_its_process_began(tmp_path, pot_log):
    open_warehouse(tmp_path / "w.duckdb", create=True).close()
    seen = _probe(["ingest", str(pot_log), "--warehouse", str(tmp_path / "w.duckdb")], tmp_path)
    assert seen["code"] == 0 and "1 ingested" in seen["stdout"]
    assert seen["made"] == [[str(pot_log)]] and seen["taken"] == [True] and seen["left"] == 0
    again = _probe(["ingest", str(pot_log), "--warehouse", str(tmp_path / "w.duckdb")], tmp_path)
    assert "1 unchanged" in again["stdout"] and again["taken"] == [True]


def test_a_read_ahead_no_ingest_takes_is_closed(tmp_path, pot_log):
    """A command line typer refuses (an option given twice, the second value wrong) ends the process
    without an ingest: the read-ahead begun for it is closed, nothing is written."""
    seen = _probe(["ingest", str(pot_log), "--warehouse", str(tmp_path / "w.duckdb"), "--protocol"], tmp_path)
    assert seen["code"] == 2 and seen["made"] == [] and seen["taken"] == []
    wrong = _probe(["ingest", str(pot_log), "--kind", "nonsense", "--warehouse", str(tmp_path / "w.duckdb")], tmp_path)
    assert wrong["made"] == [[]] and wrong["left"] == 0 and wrong["code"] != 0
    assert not (tmp_path / "w.duckdb").exists()


def test_names_are_printed_as_they_are_never_as_markup(tmp_path, pot_log):
    """File names reach the output verbatim: brackets and colons in them are not rich markup or emoji codes."""
    raw = tmp_path / "raw"
    raw.mkdir()
    odd = raw / "[bold]D01-E01[dim] :smile: [red].pot"
    odd.write_bytes(pot_log.read_bytes())
    wh = tmp_path / "w.duckdb"
    open_warehouse(wh, create=True).close()
    res = run_cli("ingest", str(odd), "--warehouse", str(wh), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert f"ingested    pot     v1 {odd} (" in res.stdout


def test_the_early_reading_knows_every_option_of_ingest_that_takes_a_value():
    """An option of `ingest` the early reading does not know only costs the head start, silently: keep
    the two lists the same."""
    import typer.main

    from hopstudy.cli import _INGEST_VALUES, app

    command = typer.main.get_command(app).commands["ingest"]
    takes_value = {name for p in command.params if p.param_type_name == "option" and not p.is_flag
                   for name in p.opts if name.startswith("--")}
    assert takes_value == set(_INGEST_VALUES)
