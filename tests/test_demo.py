"""The demo: from an empty folder to a finished report in one command, and again in the same folder."""

from __future__ import annotations

from pathlib import Path

import duckdb
import pytest
from report_support import SEED, small_demo

from hopstudy.errors import HopstudyError


def test_small_demo_from_nothing_ends_with_report_paths():
    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.strip().splitlines()
    assert lines[-2] == f"report (HTML): {run.html}"
    assert lines[-1] == f"report (PDF): {run.pdf}"
    assert run.html.stat().st_size > 50_000 and run.pdf.read_bytes()[:5] == b"%PDF-"
    assert "savings" in run.stdout and "foot 38 mm" in run.stdout
    assert (run.workdir / "raw" / "demo" / str(SEED) / "sheet.csv").is_file()
    con = duckdb.connect(str(run.warehouse), read_only=True)
    try:
        planned = {r[0] for r in con.execute("SELECT experiment_id FROM plan_slots").fetchall()}
        ran = {r[0] for r in con.execute("SELECT experiment_id FROM experiments").fetchall()}
        assert len(planned - ran) == 1 and len(ran - planned) == 1
        (extra,) = ran - planned
        assert extra.endswith("-X1")
        assert con.execute("SELECT bool_and(unplanned) FROM experiments WHERE experiment_id = ?",
                           [extra]).fetchone()[0]
        assert con.execute("SELECT count(*) FROM experiments WHERE status = 'excluded_nonpositive_charge'"
                           ).fetchone()[0] == 1
        kinds = dict(con.execute("SELECT kind, count(*) FROM raw_files GROUP BY 1").fetchall())
        assert set(kinds) == {"sheet", "charger", "passive", "pot"}
        who = con.execute("SELECT DISTINCT decided_by FROM jumps WHERE decision <> 'pending'").fetchall()
        assert who == [("hopstudy demo",)]
        pending = con.execute("SELECT count(*) FROM jumps WHERE decision = 'pending'").fetchone()[0]
        assert pending == 0
        flagged_accepted = con.execute(
            "SELECT count(*) FROM jumps WHERE decision = 'accepted' AND coalesce(auto_flags, '') <> ''").fetchone()[0]
        assert flagged_accepted == 0
        sweeps = dict(con.execute("SELECT sweep_name, count(*) FROM predictions GROUP BY 1").fetchall())
        assert sweeps.get("figure2", 0) > 0 and any(k.startswith("protocol:") for k in sweeps)
        assert con.execute("SELECT count(*) FROM predictions WHERE calibrated_joules IS NOT NULL").fetchone()[0] > 0
        assert con.execute("SELECT count(*) FROM table4_savings").fetchone()[0] == 4
    finally:
        con.close()
    html = run.html.read_text(encoding="utf-8")
    (missing,) = planned - ran
    for text in (missing, extra, "missing", "unplanned", "reordered", "hopstudy demo"):
        assert text in html


def test_demo_rerun_in_the_same_folder_starts_fresh():
    from hopstudy.demo import run_demo

    run = small_demo()
    assert run.returncode == 0, run.stderr[-2000:]
    leftover = run.workdir / "raw" / "demo" / str(SEED) / "leftover.txt"
    leftover.write_text("from the previous run")
    result = run_demo(run.workdir, seed=SEED, size="small", progress=False, formats=("html",))
    assert not leftover.exists()
    assert result.report_html == run.html and result.report_pdf is None
    con = duckdb.connect(str(result.warehouse), read_only=True)
    try:
        assert con.execute("SELECT count(*) FROM plans").fetchone()[0] == 1
        n = con.execute("SELECT count(*) FROM experiments").fetchone()[0]
    finally:
        con.close()
    assert n == result.n_experiments
    assert result.n_accepted + result.n_rejected == result.n_jumps > 0


def test_demo_never_overwrites_a_warehouse_it_did_not_make(tmp_path: Path):
    from hopstudy.demo import run_demo

    foreign = tmp_path / "lab.duckdb"
    duckdb.connect(str(foreign)).close()
    before = foreign.read_bytes()
    with pytest.raises(HopstudyError, match="was not made by this demo"):
        run_demo(tmp_path, warehouse=foreign, seed=3, size="small", progress=False)
    assert foreign.read_bytes() == before


def test_the_papers_shape_goes_by_the_protocols_content_not_its_file_name(tmp_path):
    """An edited copy in ./protocols named like the paper's protocol is planned for its own conditions; an
    unchanged copy under another name (or reformatted) is still the paper's protocol."""
    from conftest import PROTOCOL_PATH

    from hopstudy.demo import FULL, SMALL, demo_shape, find_protocol, shape_for
    from hopstudy.protocol import load_protocol

    (tmp_path / "protocols").mkdir()
    text = PROTOCOL_PATH.read_text()
    edited = tmp_path / "protocols" / PROTOCOL_PATH.name
    edited.write_text(text.replace("\njumps = 25\n", "\njumps = 10\n", 1))
    found = find_protocol(tmp_path)
    assert found == edited
    study = load_protocol(found)
    assert study.experiment.jumps == 10
    paper, shape = demo_shape(study, "full")
    assert not paper and shape == shape_for(study, "full") and shape != FULL
    assert shape.pot_duration_s < FULL.pot_duration_s

    copy = tmp_path / "my-study.toml"
    copy.write_text("# our copy\n\n" + text)
    assert demo_shape(load_protocol(copy), "full") == (True, FULL)
    assert demo_shape(load_protocol(copy), "small") == (True, SMALL)
