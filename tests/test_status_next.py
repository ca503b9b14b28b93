"""`hopstudy status` through the real CLI on a 3-day pilot, day by day: the per-day counts, the next
command at each stage, "not run yet" before the first analysis, and --format refusing what it lacks."""

from __future__ import annotations

import csv
import datetime as dt
import json
from pathlib import Path

import pytest

from hopstudy.plan import make_plan
from hopstudy.protocol import load_protocol
from hopstudy.synth.study import write_study
from tests.conftest import run_cli
from tests.test_runsheet import pilot_protocol

DATES = ["2025-06-02", "2025-06-03", "2025-06-04"]


def status(wh: Path) -> dict:
    res = run_cli("status", "--format", "json", "--warehouse", str(wh))
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def counts(st: dict, key: str) -> list[int]:
    return [d[key] for d in st["days"]]


def ok(*args: str) -> str:
    res = run_cli(*args)
    assert res.returncode == 0, res.stderr
    return res.stdout


@pytest.fixture(scope="module")
def pilot(tmp_path_factory):
    """A planned pilot and its raw files, the sheet split into one sheet per day as the lab writes them."""
    root = tmp_path_factory.mktemp("pilot")
    proto_path = pilot_protocol(root, jumps=2)  # short pot logs that still hold the protocol's jumps
    wh = root / "w.duckdb"
    ok("plan", str(proto_path), "--days", "3", "--per-day", "6", "--seed", "4", "--start", DATES[0],
       "--out", str(root / "sheets"), "--warehouse", str(wh))
    protocol = load_protocol(proto_path)
    plan = make_plan(protocol, 3, 6, "auto", 4, start=dt.date(2025, 6, 2))
    raw = root / "raw"
    write_study(raw, plan, protocol, seed=5, start_date=dt.date(2025, 6, 2), pot_duration_s=18, pot_jumps=2,
                damage_every=0)
    rows = list(csv.DictReader((raw / "sheet.csv").open(encoding="utf-8")))
    for day in (1, 2, 3):
        with (raw / f"day{day}.csv").open("w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, list(rows[0]), lineterminator="\n")
            w.writeheader()
            w.writerows(r for r in rows if r["experiment_id"].startswith(f"D{day:02d}-"))
    return root, wh, raw


def test_status_says_what_to_run_next_at_each_stage_of_the_pilot(pilot):
    _, wh, raw = pilot
    st = status(wh)
    assert [d["date"] for d in st["days"]] == DATES and counts(st, "planned") == [6, 6, 6]
    assert counts(st, "run") == [0, 0, 0] and st["analysis"] is None
    assert st["next"][0]["command"] == "hopstudy ingest raw/2025-06-02/sheet.csv"
    assert "day 1 (2025-06-02) has no sheet ingested yet; 3 planned day(s)" in st["next"][0]["reason"]

    ok("ingest", str(raw / "day1.csv"), "--warehouse", str(wh))
    st = status(wh)
    assert counts(st, "run") == [6, 0, 0] and counts(st, "ingested") == [6, 0, 0]
    assert counts(st, "segmented") == [0, 0, 0]
    assert [s["command"] for s in st["next"]] == [
        "hopstudy ingest raw/passive.csv", "hopstudy jumps", "hopstudy ingest raw/2025-06-03/sheet.csv",
        "hopstudy analyze", "hopstudy report"]
    assert st["next"][0]["reason"].startswith("6 experiment(s) wait for the passive-draw calibration")
    assert st["analysis"] == "not run yet" and st["analysis_stale"] is None
    text = ok("status", "--warehouse", str(wh))
    assert "analysis: not run yet" in text and "stale" not in text.split("analysis:")[1].splitlines()[0]
    assert "next: hopstudy ingest raw/passive.csv" in text and "then: hopstudy jumps  (6 pot log(s)" in text
    table = [line.split() for line in text.splitlines() if line.startswith(("day ", "1 ", "2 ", "3 "))]
    assert table == [["day", "date", "planned", "run", "ingested", "segmented", "reviewed", "pending", "jumps"],
                     ["1", DATES[0], "6", "6", "6", "0", "0", "0"], ["2", DATES[1], "6", "0", "0", "0", "0", "0"],
                     ["3", DATES[2], "6", "0", "0", "0", "0", "0"]]

    ok("ingest", str(raw / "passive.csv"), "--warehouse", str(wh))
    ok("jumps", "--warehouse", str(wh))
    st = status(wh)
    assert counts(st, "segmented") == [6, 0, 0] and counts(st, "pending_jumps") == [12, 0, 0]
    assert [s["command"] for s in st["next"]][:2] == ["hopstudy review", "hopstudy ingest raw/2025-06-03/sheet.csv"]
    assert st["next"][0]["reason"] == "12 jump(s) pending review"

    ok("review", "--accept-unflagged", "--by", "tester", "--warehouse", str(wh))
    st = status(wh)
    pending = st["jumps"]["pending_review"]
    assert counts(st, "pending_jumps") == [pending, 0, 0]
    assert counts(st, "reviewed")[0] == 6 - len({j.split("/")[0] for j in _pending_ids(wh)})
    for jump_id in _pending_ids(wh):
        ok("review", "--reject", jump_id, "--reason", "flagged in the pilot", "--by", "tester", "--warehouse", str(wh))
    st = status(wh)
    assert counts(st, "reviewed") == [6, 0, 0]
    assert st["next"][0]["command"] == "hopstudy ingest raw/2025-06-03/sheet.csv"

    for day in (2, 3):
        ok("ingest", str(raw / f"day{day}.csv"), "--warehouse", str(wh))
    ok("jumps", "--warehouse", str(wh))
    ok("review", "--accept-unflagged", "--by", "tester", "--warehouse", str(wh))
    for jump_id in _pending_ids(wh):
        ok("review", "--reject", jump_id, "--reason", "flagged in the pilot", "--by", "tester", "--warehouse", str(wh))
    st = status(wh)
    assert counts(st, "reviewed") == [6, 6, 6] and st["experiments"]["missing"] == 0
    assert [s["command"] for s in st["next"]] == ["hopstudy analyze", "hopstudy report"]
    assert st["next"][0]["reason"] == "the analysis has not run yet"

    ok("analyze", "--warehouse", str(wh))
    st = status(wh)
    assert st["analysis"] == "up to date" and st["analysis_stale"] is False
    assert [s["command"] for s in st["next"]] == ["hopstudy report"]
    accepted = ok("sql", "SELECT min(jump_id) FROM jumps WHERE decision = 'accepted'", "--format", "csv",
                  "--warehouse", str(wh)).splitlines()[1]
    ok("review", "--reject", accepted, "--reason", "second look", "--by", "tester", "--warehouse", str(wh))
    st = status(wh)
    assert st["analysis"] == "stale" and st["analysis_stale"] is True
    assert [(s["command"], s["reason"]) for s in st["next"]] == [
        ("hopstudy analyze", "inputs changed since the last analysis"),
        ("hopstudy report", "the tables and figures as HTML and PDF")]
    assert "analysis: stale (inputs changed" in ok("status", "--warehouse", str(wh))


def _pending_ids(wh: Path) -> list[str]:
    out = ok("sql", "SELECT jump_id FROM jumps WHERE decision = 'pending' ORDER BY 1", "--format", "csv",
             "--warehouse", str(wh))
    return out.splitlines()[1:]


def test_status_without_a_plan_says_to_plan_and_an_undated_plan_says_date(tmp_path):
    from hopstudy.status import next_steps

    empty = {"plan": {"latest_plan": "", "plans": 0, "planned_experiments": 0, "planned_days": 0}}
    assert [s.command for s in next_steps(empty, None)] == [
        "hopstudy plan PROTOCOL.toml --days N --per-day M --seed S --start YYYY-MM-DD"]
    wh = tmp_path / "w.duckdb"
    ok("plan", str(pilot_protocol(tmp_path)), "--days", "3", "--per-day", "6", "--out", str(tmp_path),
       "--warehouse", str(wh))
    st = status(wh)
    assert [d["date"] for d in st["days"]] == [None, None, None]
    assert st["next"][0]["command"] == "hopstudy ingest raw/DATE/sheet.csv"
    assert st["next"][0]["reason"].startswith("day 1 has no sheet ingested yet")


@pytest.mark.parametrize("fmt", ["yaml", "csv", "JSON", ""])
def test_status_refuses_a_format_it_does_not_print(tmp_path, fmt):
    res = run_cli("status", "--format", fmt, "--warehouse", str(tmp_path / "w.duckdb"))
    assert res.returncode == 1 and res.stdout == ""
    assert res.stderr == f"error: status: --format must be table or json, not {fmt!r}\n"
